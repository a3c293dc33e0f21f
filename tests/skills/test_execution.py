"""Trajectory execution with monitoring and the closed-loop pour spliced into a plan (fake lab)."""

from __future__ import annotations

import math

import pytest

from bench.pour_plant import PourPlant
from schemas.planner import PlanReply, PlanStats, Segment, TrajectoryPoint
from schemas.sim import UnexpectedContact
from schemas.skills import PourSpec
from services.skills.execution import TRACKING_LIMIT_RAD, execute_plan, phases, trajectory
from services.skills.ports import SkillError
from tests.skills.fakes import FakeLab, FakeResult

Q = (0.0, -1.2, 1.4, -0.2, 1.57, 0.0)


def plan_with_pour() -> PlanReply:
    qs = [Q, (0.1, *Q[1:]), (0.2, *Q[1:]), (0.3, *Q[1:]), (0.3, *Q[1:5], 1.3), (0.3, *Q[1:]), (0.4, *Q[1:])]
    pts = tuple(TrajectoryPoint(t_s=float(k), q_rad=q) for k, q in enumerate(qs))  # type: ignore[arg-type]
    ops = ["MoveFree", "SidePick", "MoveHolding", "Pour", "Pour", "MoveHolding"]
    # the fake's pour path turns j6 only, so its tilt is j6: 1.3 rad over the first Pour segment
    segs = tuple(Segment(operator=o, start=k, end=k + 1, holding="beaker_A" if k >= 2 else "",  # type: ignore[arg-type]
                         tilt_deg=math.degrees(1.3) if k == 3 else 0.0)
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


def test_phases_cut_the_plan_at_the_grasp_and_the_pour() -> None:
    ph = phases(plan_with_pour())
    assert [p.kind for p in ph] == ["run", "grasp", "run", "pour", "run"]
    assert [len(p.points) for p in ph] == [3, 0, 2, 0, 2]
    assert ph[1].object_id == "beaker_A" and ph[3].object_id == "beaker_A"
    assert ph[0].allowed == ("beaker_A",)  # the approach ends with the fingers around it
    assert ph[2].allowed == () and [s.operator for s in ph[3].pours] == ["Pour", "Pour"]


def test_phases_release_where_holding_stops_and_allow_the_released_object() -> None:
    qs = [(0.1 * k, *Q[1:]) for k in range(5)]
    pts = tuple(TrajectoryPoint(t_s=float(k), q_rad=q) for k, q in enumerate(qs))  # type: ignore[arg-type]
    held = ["", "bottle_A", "bottle_A", ""]
    segs = tuple(Segment(operator=o, start=k, end=k + 1, holding=h)  # type: ignore[arg-type]
                 for k, (o, h) in enumerate(zip(["MoveFree", "Pick", "MoveHolding", "Place"], held, strict=True)))
    plan = PlanReply(points=pts, segments=segs, stats=plan_with_pour().stats)
    ph = phases(plan)
    assert [(p.kind, p.object_id) for p in ph] == [("run", ""), ("grasp", "bottle_A"), ("run", ""),
                                                     ("release", "bottle_A"), ("run", "")]
    assert ph[4].allowed == ("bottle_A",) and ph[4].points[0] == pts[3]
    lab = FakeLab(PourPlant("water", seed=1), within_reach="bottle_A")
    assert execute_plan(lab, lab, lab, plan, None) is None
    assert lab.calls == ["run 2", "grip close", "run 3", "grip open", "run 2"] and lab.held is None


def test_a_grasp_that_takes_hold_of_nothing_stops_with_the_object_named() -> None:
    lab = FakeLab(PourPlant("water", seed=1), within_reach=None)
    with pytest.raises(SkillError, match="grasp of beaker_A with the two_finger: not held") as e:
        execute_plan(lab, lab, lab, plan_with_pour(), None)
    assert e.value.error.object_id == "beaker_A" and lab.calls[-1] == "stop"


@pytest.mark.parametrize("reagent", ["water", "glycerol_80"])
def test_plan_with_a_pour_pours_closed_loop_to_the_target(reagent: str) -> None:
    lab = FakeLab(PourPlant(reagent, seed=2, fill_ml=60.0))
    target_g = 8.0
    out = execute_plan(lab, lab, lab, plan_with_pour(), PourSpec(target_g=target_g, reagent=reagent, source="beaker_A",
                                                                 source_volume_ml=60.0, target="flask_B"))
    lab.plant.land_all()
    assert out is not None and abs(lab.plant.landed_g - target_g) <= 0.2
    assert out.poured_g == pytest.approx(lab.plant.landed_g, abs=0.1)  # what the scale saw is what landed
    assert lab.calls == ["run 3", "grip close", "run 2", "run 2"]  # to the pour, then on; the tilt was closed-loop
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


def test_an_object_that_slips_out_mid_motion_is_named_as_a_slip_not_a_contact() -> None:
    lab = FakeLab(PourPlant("water", seed=1), results=[FakeResult(slipped=("beaker_A",))])
    with pytest.raises(SkillError, match="beaker_A slipped out of the grasp") as e:
        execute_plan(lab, lab, lab, plan_with_pour(), PourSpec(target_g=5, reagent="water", source="beaker_A",
                                                               source_volume_ml=60, target="flask_B"))
    assert e.value.error.object_id == "beaker_A" and lab.calls[-1] == "stop"


class LaggingLab(FakeLab):
    """An arm that ends each motion ``lag`` rad behind on j1 and closes half the gap per sleep (or none)."""

    def __init__(self, *args: object, lag: float, closes: bool = True, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.lag, self.closes = lag, closes
        self.gap = 0.0
        self.tilted_with_gap = 0.0  # the largest gap seen while a tilt rate was commanded

    def run(self, trajectory):  # type: ignore[no-untyped-def]
        r = super().run(trajectory)
        self.gap = self.lag
        return r

    def joints(self):  # type: ignore[no-untyped-def]
        q = list(self.q)
        q[0] -= self.gap
        return tuple(q)

    def sleep_s(self, sim_seconds: float) -> None:
        if self.rate > 0:
            self.tilted_with_gap = max(self.tilted_with_gap, self.gap)
        super().sleep_s(sim_seconds)
        if self.closes:
            self.gap /= 2


def test_the_pour_starts_only_once_the_arm_is_at_its_first_point() -> None:
    spec = PourSpec(target_g=6.0, reagent="water", source="beaker_A", source_volume_ml=60.0, target="flask_B")
    lab = LaggingLab(PourPlant("water", seed=2, fill_ml=60.0), lag=0.05)
    out = execute_plan(lab, lab, lab, plan_with_pour(), spec)
    assert out is not None and abs(out.error_g) <= 0.2
    assert lab.tilted_with_gap <= 2e-3  # no tilt commanded while the arm was still arriving
    stuck = LaggingLab(PourPlant("water", seed=2, fill_ml=60.0), lag=0.05, closes=False)
    with pytest.raises(SkillError, match="from the pour's start after .* nothing was tilted") as e:
        execute_plan(stuck, stuck, stuck, plan_with_pour(), spec)
    assert e.value.error.code == "execution_failed" and stuck.plant.tilt == 0.0 and stuck.calls[-1] == "stop"
