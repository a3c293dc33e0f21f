"""Trajectory execution with monitoring and the closed-loop pour spliced into a plan (fake lab)."""

from __future__ import annotations

import pytest

from bench.pour_plant import PourPlant
from schemas.planner import PlanReply, PlanStats, Segment, TrajectoryPoint
from schemas.sim import UnexpectedContact
from schemas.skills import PourSpec
from services.skills.execution import TRACKING_LIMIT_RAD, execute_plan, split_at_pour, trajectory
from services.skills.ports import SkillError
from tests.skills.fakes import FakeLab, FakeResult

Q = (0.0, -1.2, 1.4, -0.2, 1.57, 0.0)


def plan_with_pour() -> PlanReply:
    qs = [Q, (0.1, *Q[1:]), (0.2, *Q[1:]), (0.3, *Q[1:]), (0.3, *Q[1:5], 1.3), (0.3, *Q[1:]), (0.4, *Q[1:])]
    pts = tuple(TrajectoryPoint(t_s=float(k), q_rad=q) for k, q in enumerate(qs))  # type: ignore[arg-type]
    ops = ["MoveFree", "SidePick", "MoveHolding", "Pour", "Pour", "MoveHolding"]
    segs = tuple(Segment(operator=o, start=k, end=k + 1, holding="beaker_A" if k >= 2 else "")  # type: ignore[arg-type]
                 for k, o in enumerate(ops))
    return PlanReply(points=pts, segments=segs, stats=PlanStats(attempts=1, planning_time_s=0.1, particles=8,
                                                                steps=1, satisfied_particles=8, max_tilt_deg=1.0))


def test_trajectory_starts_at_zero_from_the_current_joints() -> None:
    pts = [TrajectoryPoint(t_s=5.0, q_rad=(0.5, *Q[1:])), TrajectoryPoint(t_s=6.0, q_rad=(0.6, *Q[1:]))]  # type: ignore[arg-type]
    tr = trajectory(pts, Q)  # type: ignore[arg-type]
    assert tr.t_s[0] == 0.0 and tr.q_rad[0] == Q and len(tr.q_rad) == 3
    assert list(tr.t_s) == sorted(tr.t_s) and tr.t_s[1] == pytest.approx(0.5)  # 0.5 rad at 1 rad/s
    same = trajectory(pts, pts[0].q_rad)
    assert len(same.q_rad) == 2 and same.t_s == (0.0, 1.0)
    with pytest.raises(SkillError, match="empty trajectory"):
        trajectory([], Q)  # type: ignore[arg-type]


def test_split_at_pour_keeps_the_points_around_it() -> None:
    before, pours, after = split_at_pour(plan_with_pour())
    assert len(before) == 4 and [s.operator for s in pours] == ["Pour", "Pour"] and len(after) == 2


@pytest.mark.parametrize("reagent", ["water", "glycerol_80"])
def test_plan_with_a_pour_pours_closed_loop_to_the_target(reagent: str) -> None:
    lab = FakeLab(PourPlant(reagent, seed=2, fill_ml=60.0))
    target_g = 8.0
    out = execute_plan(lab, lab, lab, plan_with_pour(), PourSpec(target_g=target_g, reagent=reagent, source="beaker_A",
                                                                 source_volume_ml=60.0, target="flask_B"))
    lab.plant.land_all()
    assert out is not None and abs(lab.plant.landed_g - target_g) <= 0.2
    assert out.poured_g == pytest.approx(lab.plant.landed_g, abs=0.1)  # what the scale saw is what landed
    assert lab.calls == ["run 4", "run 2"]  # to the pour, then on from it; the tilt was closed-loop
    assert lab.plant.tilt == 0.0


def test_tracking_error_or_contact_aborts_and_stops_the_arm() -> None:
    lab = FakeLab(PourPlant("water", seed=1), results=[FakeResult(max_tracking_error_rad=TRACKING_LIMIT_RAD * 2)])
    plan = plan_with_pour()
    with pytest.raises(SkillError, match="tracking error .* exceeds"):
        execute_plan(lab, lab, lab, plan, PourSpec(target_g=5, reagent="water", source="beaker_A",
                                                   source_volume_ml=60, target="flask_B"))
    assert lab.calls[-1] == "stop"
    touch = UnexpectedContact(robot_geom="fr5_link3_geom", robot_part="fr5_link3", other="box_A", first_s=0.4,
                              max_depth_m=0.003)
    lab = FakeLab(PourPlant("water", seed=1), results=[FakeResult(contacts=(touch,))])
    with pytest.raises(SkillError, match="unexpected contact of fr5_link3 with box_A"):
        execute_plan(lab, lab, lab, plan, PourSpec(target_g=5, reagent="water", source="beaker_A",
                                                   source_volume_ml=60, target="flask_B"))
    with pytest.raises(SkillError, match="gives no pour target"):
        execute_plan(FakeLab(PourPlant("water", seed=1)), lab, lab, plan, None)
