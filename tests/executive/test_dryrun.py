"""The kinematic dry-run lab: grounding, exact execution, and Algorithm 1 run in-process on it."""

from __future__ import annotations

import random

import msgspec
import pytest
import torch

from models import load_layout
from schemas.base import Pose
from schemas.llm import InventoryItem, Move, ReasonRequest
from schemas.planner import PlacedObject, PlanReply, PlanStats, Segment, TrajectoryPoint
from schemas.skills import PourSpec
from services.executive.dryrun import NON_TARGET_INFLATE_M, DryRunLab, InProcessLanguage, InProcessPlanner
from services.executive.notebook import Notebook
from services.executive.ports import PortError
from services.executive.workflow import Workflow
from services.planner.scenes import Q_HOME, labware_object, world_state
from tests.executive.fakes import FakeLanguage, FakePlanner

Q1 = (0.1, -1.2, 1.1, -0.3, 1.4, 0.2)


def lab() -> DryRunLab:
    grid = load_layout().grid
    objs = (labware_object("bottle_A", *grid.centre("G2"), 0.0, False),
            labware_object("beaker_A", *grid.centre("G7"), 0.0, False))
    return DryRunLab(world_state(objs, None), Q_HOME, tool="three_finger")


def reply(placed: tuple[PlacedObject, ...]) -> PlanReply:
    return PlanReply(points=(TrajectoryPoint(t_s=0.0, q_rad=Q_HOME), TrajectoryPoint(t_s=1.0, q_rad=Q1)),
                     segments=(Segment(operator="MoveFree", start=0, end=1),), placed=placed,
                     stats=PlanStats(attempts=1, planning_time_s=0.1, particles=8, steps=1, satisfied_particles=1,
                                     max_tilt_deg=0.0))


def test_ground_inflates_only_non_targets_and_reports_missing_objects() -> None:
    w = lab().ground(("bottle_A",), ("bottle_A", "flask_Z"), "suction")
    inflate = {o.id: (o.inflate_m, o.is_target) for o in w.objects}
    assert inflate == {"bottle_A": (0.0, True), "beaker_A": (NON_TARGET_INFLATE_M, False)}
    assert w.mounted_tool == "suction"
    assert [(e.code, e.object_id) for e in w.errors] == [("unavailable", "flask_Z")]


def test_execute_puts_objects_where_the_plan_put_them_and_the_arm_at_its_last_point() -> None:
    L = lab()
    x, y = load_layout().grid.centre("G11")
    pose = Pose(position_m=(x + 0.01, y - 0.02, 0.07), quat_wxyz=(0.0, 0.0, 0.0, 1.0))
    out = L.execute(reply((PlacedObject(object_id="bottle_A", pose=pose), PlacedObject(object_id="stir_bar",
                                                                                       pose=pose))), None)
    assert out is None and L.q == Q1
    assert L.cell_of("bottle_A") == "G11" and L.cell_of("beaker_A") == "G7"
    bottle = next(o for o in L.world.objects if o.id == "bottle_A")
    assert bottle.pose == pose
    assert L.world.grid["G11"] == "bottle_A" and L.world.grid["G2"] is None
    assert L.unplaced == ["stir_bar"]  # the stir bar carries no tag: the World State does not list it
    spec = PourSpec(target_g=7.89, reagent="ethanol", source="beaker_A", source_volume_ml=50.0, target="bottle_A")
    pour = L.execute(reply(()), spec)
    assert pour is not None and (pour.poured_g, pour.error_g) == (7.89, 0.0)
    with pytest.raises(PortError, match="no points"):
        L.execute(msgspec.structs.replace(reply(()), points=()), None)


def test_workflow_on_the_dry_run_moves_the_object_to_the_fake_plans_pose() -> None:
    L = lab()
    inv = (InventoryItem(id="bottle_A", kind="bottle"), InventoryItem(id="beaker_A", kind="beaker"))
    planner = FakePlanner()
    wf = Workflow("r", language=FakeLanguage((Move(object="bottle_A", place="G4"),)), perception=L, planner=planner,
                  skills=L, lab=Notebook(inv), progress=lambda p: None)
    rep = wf.run("move bottle_A to G4")
    assert rep.status == "succeeded"
    assert L.calls == ["execute MoveFree-Pick-MoveHolding-Place", "execute MoveFree"]  # the plan, then the park
    assert L.cell_of("bottle_A") == "G4"  # FakePlanner places at (0.3, -0.27): G4's centre
    assert planner.goals == [("MoveGoal", "three_finger"), ("ParkGoal", "three_finger")]


def test_in_process_language_refuses_like_the_service() -> None:
    lang = InProcessLanguage()
    with pytest.raises(PortError) as e:
        lang.reason(ReasonRequest(current=Move(object="flask_Z", place="G4"), objects=()))
    assert e.value.error.code == "unknown_object" and e.value.error.object_id == "flask_Z"
    inv = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=20.0, reagent="water"),)
    gen = lang.generate("stir beaker_A for 10 s", inv)
    assert gen.protocol is not None and lang.validate(gen.protocol.xdl, inv).ok


def test_a_real_move_plans_and_the_object_ends_where_the_plan_put_it() -> None:
    torch.set_num_threads(1)
    grid = load_layout().grid
    rng = random.Random(3)
    x, y = grid.centre("G6")
    objs = (labware_object("flask_A", x + rng.uniform(-0.02, 0.02), y + rng.uniform(-0.02, 0.02), 0.3, False),
            labware_object("beaker_C", *grid.centre("G11"), 0.0, False))
    L = DryRunLab(world_state(objs, None), Q_HOME, tool="three_finger")
    planner = InProcessPlanner(particles=64, time_budget_s=60.0)
    inv = (InventoryItem(id="flask_A", kind="flask"), InventoryItem(id="beaker_C", kind="beaker"))
    replies: list[PlanReply] = []

    def plan(*args):  # type: ignore[no-untyped-def]
        replies.append(InProcessPlanner.plan(planner, *args))
        return replies[-1]

    wf = Workflow("real", language=InProcessLanguage(), perception=L, planner=planner, skills=L, lab=Notebook(inv),
                  progress=lambda p: None)
    planner.plan = plan  # type: ignore[method-assign]
    rep = wf.run("move flask_A to G10")
    assert rep.status == "succeeded", rep.error
    assert [c.goal for c in planner.calls] == ["MoveGoal", "ParkGoal"] and all(c.ok for c in planner.calls)
    placed = {p.object_id: p.pose for p in replies[0].placed}
    flask = next(o for o in L.world.objects if o.id == "flask_A")
    assert flask.pose == placed["flask_A"] and L.cell_of("flask_A") == "G10"
    gx, gy = grid.centre("G10")
    assert abs(flask.pose.position_m[0] - gx) < 0.075 and abs(flask.pose.position_m[1] - gy) < 0.09
    assert L.q == replies[-1].points[-1].q_rad  # parked: the arm at the park plan's last point
    assert L.world.grid["G6"] is None and L.world.grid["G10"] == "flask_A"
