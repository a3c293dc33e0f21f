"""The planner's feasibility test: which blocks of a goal have keyframes clear of the static world,
and which neighbour makes a block impossible. Checked against the exhaustive grid of
``bench/grasp_grid.py`` on the benchmark scenes it names (Transfer seeds 21 and 41 have no clear
first grasp; 22 has some)."""

from __future__ import annotations

import msgspec
import pytest
import torch

from schemas.base import Error
from schemas.planner import FeasibilityReply, MoveGoal, PlanRequest
from services.planner.evaluator import Evaluator
from services.planner.feasibility import BLAME_AFTER, DRAWS, ROUNDS, _block_verdict, check
from services.planner.optimizer_cfg import OptimizerCfg
from services.planner.robot import RobotModel
from services.planner.scenes import START_CONFIGS, labware_object, random_scene, world_state
from services.planner.seeding import block_clear
from services.planner.skeletons import build_problem
from services.planner.world import build_world, scene_from_request


def request(task: str, seed: int) -> PlanRequest:
    world, goal, tool = random_scene(task, seed)
    return PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=START_CONFIGS["park"], seed=seed)


def checked(req: PlanRequest) -> FeasibilityReply:
    r = check(req)
    assert isinstance(r, FeasibilityReply), r
    return r


def test_a_grasp_closed_by_one_neighbour_names_that_neighbour() -> None:
    r = checked(request("transfer", 21))
    assert [b.operator for b in r.blocks] == ["pick", "pour", "place"]
    pick = r.blocks[0]
    assert (pick.object_id, pick.clear, pick.freed_by) == ("beaker_A", 0, ("flask_D",))
    assert pick.drawn >= BLAME_AFTER  # drawn at least that often before a neighbour is named
    assert pick.fixed_by == ()  # a neighbour frees it: nothing fixed is blamed
    assert r.blocking == ("flask_D",)
    # and with flask_D elsewhere (taken off the bench) the pick has clear draws
    world = msgspec.structs.replace(request("transfer", 21).world, objects=tuple(
        o for o in request("transfer", 21).world.objects if o.id != "flask_D"))
    free = checked(msgspec.structs.replace(request("transfer", 21), world=world))
    assert free.blocks[0].clear > 0 and free.blocking == ()


def test_a_grasp_only_a_tool_in_the_rack_closes_names_that_tool_as_fixed() -> None:
    # beaker_A in the left storage strip beside the hanging suction tool: no top grasp clears the tool
    beaker = labware_object("beaker_A", 0.14, 0.45, 0.0, True)
    r = checked(PlanRequest(world=world_state((beaker,), None), goal=MoveGoal(object_id="beaker_A", cell="G1"),
                            tool="three_finger", q_start_rad=START_CONFIGS["park"]))
    pick, place = r.blocks
    assert (pick.operator, pick.clear, pick.freed_by, pick.fixed_by) == ("pick", 0, (), ("suction@rack",))
    assert pick.drawn == DRAWS * ROUNDS  # every round is drawn before anything fixed is named
    assert place.clear > 0 and place.fixed_by == () and r.blocking == ()
    # a step away from the rack it has clear grasps, and nothing is named
    away = labware_object("beaker_A", 0.02, 0.43, 0.0, True)
    free = checked(PlanRequest(world=world_state((away,), None), goal=MoveGoal(object_id="beaker_A", cell="G1"),
                               tool="three_finger", q_start_rad=START_CONFIGS["park"]))
    assert free.blocks[0].clear > 0 and all(b.fixed_by == () for b in free.blocks)


def test_a_scene_with_clear_grasps_blames_nobody() -> None:
    r = checked(request("transfer", 22))
    assert all(b.clear > 0 for b in r.blocks) and r.blocking == ()
    assert all(b.freed_by == () for b in r.blocks)


def test_every_block_of_a_stir_is_tested() -> None:
    r = checked(request("stir", 4))
    assert [(b.operator, b.object_id) for b in r.blocks] == [("pick", "flask_A"), ("place", "flask_A"),
                                                              ("pick", "stir_bar"), ("drop", "stir_bar")]
    assert all(0 < b.clear <= b.drawn for b in r.blocks)


@pytest.mark.parametrize(("task", "seed"), [("stir", 4), ("transfer", 22), ("move", 3)])
def test_the_clear_verdict_is_the_optimisers_conditioning_test(task: str, seed: int) -> None:
    # the one-pass verdict per obstacle agrees, draw by draw, with seeding.block_clear on the whole world
    req = request(task, seed)
    scene = scene_from_request(req.world, req.goal, req.tool)
    robot = RobotModel.shared(req.tool, "cpu")
    pb = build_problem(scene, req.goal, req.tool, 128, seed=seed, dtype=robot.kin.dtype)
    static = build_world(scene, exclude=pb.moved, dtype=robot.kin.dtype)
    ev = Evaluator(pb, robot, static, torch.tensor(req.q_start_rad, dtype=robot.kin.dtype), OptimizerCfg())
    for blk in pb.blocks:
        fns = [fn for _, fn in pb.keyframes[blk.kf_start : blk.kf_end]]
        clear, freed = _block_verdict(ev, pb, blk)
        assert torch.equal(clear, block_clear(ev, pb.params, fns, torch.arange(128))), blk.name
        assert not freed[:, 0].any() and not (freed.any(1) & clear).any()  # never the table, never a clear draw


def test_a_request_it_cannot_take_is_a_typed_error() -> None:
    req = request("move", 0)
    bad = check(msgspec.structs.replace(req, goal=MoveGoal(object_id="beaker_Z", cell="G1")))
    assert isinstance(bad, Error) and (bad.code, bad.object_id) == ("unknown_object", "beaker_Z")
    tool = check(msgspec.structs.replace(req, tool="spatula"))
    assert isinstance(tool, Error) and (tool.code, tool.field) == ("invalid_request", "tool")


@pytest.mark.parametrize("seed", [41])
def test_a_grasp_any_of_several_neighbours_closes_lists_them_nearest_first(seed: int) -> None:
    r = checked(request("transfer", seed))
    pick = r.blocks[0]
    assert pick.clear == 0 and len(pick.freed_by) >= 2
    world = request("transfer", seed).world
    src = next(o for o in world.objects if o.id == pick.object_id).pose.position_m
    dist = [((o.pose.position_m[0] - src[0]) ** 2 + (o.pose.position_m[1] - src[1]) ** 2) ** 0.5
            for f in pick.freed_by for o in world.objects if o.id == f]
    assert dist == sorted(dist)
