"""Can each block of a goal be done at all, and which neighbour makes it impossible?

The planner's cheap test, run before a plan: for every operator block of the goal's skeleton (a
Pick, the Place onto the stirrer, the drop of the stir bar, ...), ``draws`` particles drawn from
the block's own samplers (the paper's eqs. 4-6) are tested keyframe by keyframe for an IK branch
within the joint limits whose arm and tool spheres clear the static world under the planner's
margins (``seeding.block_clear``, the test the optimiser conditions its particles on). A block
none of whose draws is clear is then tested once more for each nearby object with that object
taken out of the world; the objects whose absence gives clear draws are the ones that block it.

That is the planner's answer to "blocking" (the issue the Action Reasoner's footprint discs
cannot see: the arm's links, the tool's housing, the approach direction): the executive asks it
before planning a step and has the reasoner find each such neighbour a cell. A block that stays
without a clear draw with every neighbour gone is left to the plan: draws are a sample, and the
plan's own conditioning draws up to 16 rounds more (``seeding.CONDITION_ROUNDS``).

Its cost is the draws' IK and one sphere test per keyframe, once per block, and again for each
neighbour tried where a block has no clear draw (figures in docs/benchmarks.md).
"""

from __future__ import annotations

import math
import time

import msgspec
import torch

from schemas.base import Error
from schemas.planner import BlockFeasibility, FeasibilityReply, PlanRequest
from services.planner.evaluator import Evaluator
from services.planner.geometry import G_TIP
from services.planner.optimizer_cfg import OptimizerCfg
from services.planner.planner import exact_around_held
from services.planner.problem import Block, Problem
from services.planner.robot import RobotModel
from services.planner.seeding import block_clear
from services.planner.skeletons import build_problem, tools_for
from services.planner.world import RequestError, Scene, build_world, exact_where_touching, scene_from_request

DRAWS = 128
ROUNDS = 16
"""Rounds of DRAWS a block gets while none is clear: a side grasp beside the stirrer has a clear
window of about 15 degrees of approach at the top of its height range (2-19 of a 2400-point grid),
which a few hundred draws often miss; an easy block is done after one round."""
NEAR_M = 0.30
"""How far (horizontally, m) from the object a block handles a neighbour may stand and still be tried
as its blocker: beyond the reach of the arm's lower links and the tool around a grasp."""


def check(req: PlanRequest, draws: int = DRAWS, rounds: int = ROUNDS,
          cfg: OptimizerCfg | None = None) -> FeasibilityReply | Error:
    """The feasibility of every block of ``req``'s goal, and the objects that block the blocks that
    have no clear draw; or the planner's Error for a request it cannot take (a World State with
    errors, an unknown object, a tool the goal cannot use). A block is drawn ``draws`` at a time, up
    to ``rounds`` times while none is clear. The scene is the one a plan sees: objects the start
    configuration or a picked object already reach into are taken with their exact shapes."""
    t0 = time.perf_counter()
    cfg = cfg or OptimizerCfg()
    if req.tool not in tools_for(req.goal):
        return Error(code="invalid_request", field="tool", service="planner",
                     message=f"unknown tool {req.tool!r} for {type(req.goal).__name__}; tools: "
                     f"{', '.join(map(repr, tools_for(req.goal)))}")
    try:
        scene = scene_from_request(req.world, req.goal, req.tool)
    except RequestError as e:
        return msgspec.structs.replace(e.error, service="planner")
    robot = RobotModel.shared(req.tool, cfg.device)
    dt, dev = robot.kin.dtype, robot.device
    q0 = torch.tensor(req.q_start_rad, dtype=dt, device=dev)
    solid = robot.spheres.group != G_TIP
    scene, _ = exact_where_touching(scene, robot.centers(robot.frames(q0))[solid], robot.radii[solid])
    pbs = [build_problem(scene, req.goal, req.tool, draws, seed=req.seed * rounds, dtype=dt, device=dev)]
    scene, _ = exact_around_held(scene, pbs[0])
    moved = pbs[0].moved
    movable = {o.id for o in req.world.objects} - moved
    evaluators: dict[tuple[int, str], Evaluator] = {}

    def clear(i: int, k: int, without: str = "") -> int:
        """Clear draws of block ``i`` in round ``k``, with object ``without`` taken out of the world."""
        while len(pbs) <= k:  # later rounds' draws, made when a round finds no clear one
            pbs.append(build_problem(scene, req.goal, req.tool, draws, seed=req.seed * rounds + len(pbs), dtype=dt,
                                     device=dev))
        if (k, without) not in evaluators:
            static = build_world(scene, exclude=moved | ({without} if without else set()), dtype=dt, device=dev)
            evaluators[k, without] = Evaluator(pbs[k], robot, static, q0, cfg)
        pb, blk = pbs[k], pbs[k].blocks[i]
        fns = [fn for _, fn in pb.keyframes[blk.kf_start : blk.kf_end]]
        return int(block_clear(evaluators[k, without], pb.params, fns, torch.arange(draws, device=dev)).sum())

    def rounds_clear(i: int, without: str = "") -> tuple[int, int]:
        """(clear draws, draws tried): round after round until one has a clear draw."""
        for k in range(rounds):
            n = clear(i, k, without)
            if n:
                return n, (k + 1) * draws
        return 0, rounds * draws

    blocks: list[BlockFeasibility] = []
    blocking: list[str] = []
    for i, blk in enumerate(pbs[0].blocks):
        if blk.kf_end == blk.kf_start:
            continue
        n, tried = rounds_clear(i)
        freed = [oid for oid in _near(scene, pbs[0], blk, movable) if n == 0 and rounds_clear(i, oid)[0] > 0]
        blocks.append(BlockFeasibility(operator=blk.name, object_id=_subject(pbs[0], blk), clear=n, drawn=tried,
                                       freed_by=tuple(freed)))
        blocking += [f for f in freed if f not in blocking]
    return FeasibilityReply(header=req.header, blocks=tuple(blocks), blocking=tuple(blocking),
                            seconds=round(time.perf_counter() - t0, 4))


def _subject(pb: Problem, blk: Block) -> str:
    """The object a block handles: the picked one (``beaker_A:alpha``), or the held one a place or a
    drop puts down (``flask_A@stirrer:x``)."""
    keys = list(pb.params)[blk.params_start : blk.params_end]
    return keys[0].removeprefix("fixed:").split(":")[0].split("@")[0].split(">")[0] if keys else ""


def _near(scene: Scene, pb: Problem, blk: Block, movable: set[str]) -> list[str]:
    """Movable objects within NEAR_M (horizontally) of where the block works, the mean of its
    keyframes' TCP positions over the draws; nearest first."""
    xy = torch.stack([fn(pb.params)[:, :2, 3] for _, fn in pb.keyframes[blk.kf_start : blk.kf_end]]).mean((0, 1))
    x, y = float(xy[0]), float(xy[1])
    dist = sorted((math.hypot(o.pose.position_m[0] - x, o.pose.position_m[1] - y), o.id)
                  for o in scene.objects if o.id in movable)
    return [oid for d, oid in dist if d <= NEAR_M]
