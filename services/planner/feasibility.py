"""Can each block of a goal be done at all, and which neighbour makes it impossible?

The planner's cheap test, run before a plan: for every operator block of the goal's skeleton (a
Pick, the Place onto the stirrer, the drop of the stir bar, ...), ``draws`` particles drawn from
the block's own samplers (the paper's eqs. 4-6) are tested keyframe by keyframe for an IK branch
within the joint limits whose arm and tool spheres clear the static world under the planner's
margins (the verdict of ``seeding.block_clear``, the test the optimiser conditions its particles
on). A block none of whose draws is clear is blocked by each nearby object whose absence would
give clear draws: draws whose every keyframe has a branch that meets that object and nothing else.
One that no neighbour frees, after every round, names the fixed bodies that do (``fixed_by``: the
stirrer, the scale, a tool hanging in the rack), which the executive refuses the step on.

One pass does both: every IK branch of every keyframe is tested against each obstacle apart, so
a draw that meets only one movable neighbour shows that neighbour at once.

That is the planner's answer to "blocking" (the issue the Action Reasoner's footprint discs
cannot see: the arm's links, the tool's housing, the approach direction): the executive asks it
before planning a step and has the reasoner find each such neighbour a cell. A block that stays
without a clear draw with every neighbour gone is left to the plan: draws are a sample, and the
plan's own conditioning draws up to 16 rounds more (``seeding.CONDITION_ROUNDS``).

Its cost is the draws' IK and one sphere test per keyframe, once per block and round (figures in
docs/benchmarks.md).
"""

from __future__ import annotations

import math
import time

import msgspec
import torch
from torch import Tensor

from schemas.base import Error
from schemas.planner import BlockFeasibility, FeasibilityReply, PlanRequest
from services.planner.evaluator import Evaluator
from services.planner.ik import ik_all
from services.planner.optimizer_cfg import OptimizerCfg
from services.planner.planner import exact_around_held, exact_around_start, request_scene
from services.planner.problem import Block, Problem, select
from services.planner.robot import RobotModel
from services.planner.skeletons import build_problem
from services.planner.world import Scene, build_world

DRAWS = 128
ROUNDS = 16
"""Rounds of DRAWS a block gets while none is clear: a side grasp beside the stirrer has a clear
window of about 15 degrees of approach at the top of its height range (2-19 of a 2400-point grid),
which a few hundred draws often miss; an easy block is done after one round."""
BLAME_AFTER = 512
"""Draws after which a block that has no clear one but some that only a neighbour spoils stops
drawing: that neighbour is named. Only a block that no neighbour explains gets every round."""
NEAR_M = 0.30
"""How far (horizontally, m) from where a block works a neighbour may stand and still be named as
its blocker: beyond the reach of the arm's lower links and the tool around a grasp."""


def check(req: PlanRequest, draws: int = DRAWS, rounds: int = ROUNDS,
          cfg: OptimizerCfg | None = None) -> FeasibilityReply | Error:
    """The feasibility of every block of ``req``'s goal, and the objects that block the blocks that
    have no clear draw; or the planner's Error for a request it cannot take (a World State with
    errors, an unknown object, a tool the goal cannot use). A block is drawn ``draws`` at a time, up
    to ``rounds`` times while none is clear. The scene is the one a plan sees: objects the start
    configuration or a picked object already reach into are taken with their exact shapes."""
    t0 = time.perf_counter()
    cfg = cfg or OptimizerCfg()
    scene = request_scene(req)
    if isinstance(scene, Error):
        return msgspec.structs.replace(scene, service="planner")
    robot = RobotModel.shared(req.tool, cfg.device)
    dt, dev = robot.kin.dtype, robot.device
    q0 = torch.tensor(req.q_start_rad, dtype=dt, device=dev)
    scene, _ = exact_around_start(scene, robot, q0)
    pbs = [build_problem(scene, req.goal, req.tool, draws, seed=req.seed * rounds, dtype=dt, device=dev)]
    scene, _ = exact_around_held(scene, pbs[0])
    static = build_world(scene, exclude=pbs[0].moved, dtype=dt, device=dev)
    ev = Evaluator(pbs[0], robot, static, q0, cfg)
    movable = {o.id for o in req.world.objects} - pbs[0].moved
    columns = torch.tensor([j for j, name in enumerate(static.names) if name in movable], dtype=torch.long)
    # what never moves: the equipment and the tools hanging in the rack (the table, column 0, is no blocker)
    fixed = torch.tensor([j for j, name in enumerate(static.names) if j and name not in movable
                          and name not in pbs[0].moved], dtype=torch.long)

    blocks: list[BlockFeasibility] = []
    blocking: list[str] = []
    for i, blk in enumerate(pbs[0].blocks):
        if blk.kf_end == blk.kf_start:
            continue
        n, freed_cols, tried = 0, torch.zeros(len(static.names), dtype=torch.bool, device=dev), 0
        for k in range(rounds):
            while len(pbs) <= k:  # a later round's draws, made only when the earlier ones had no clear one
                pbs.append(build_problem(scene, req.goal, req.tool, draws, seed=req.seed * rounds + len(pbs),
                                         dtype=dt, device=dev))
            pb = pbs[k]
            clear, freed = _block_verdict(ev, pb, pb.blocks[i])
            n, tried = int(clear.sum()), tried + draws
            freed_cols |= freed.any(0)
            if n or (tried >= BLAME_AFTER and bool(freed_cols[columns].any())):
                break
        near = _near(scene, pbs[0], blk, {static.names[j] for j in columns.tolist() if bool(freed_cols[j])})
        freed_by = tuple(near) if n == 0 else ()
        # fixed equipment is named only after every round found no clear draw and no neighbour to blame:
        # the executive refuses the step on it, and a clear window a few hundred draws miss is common
        # beside the stirrer (ROUNDS)
        fixed_by = tuple(_near(scene, pbs[0], blk, {static.names[j] for j in fixed.tolist() if bool(freed_cols[j])})
                         ) if n == 0 and not freed_by and tried >= draws * rounds else ()
        blocks.append(BlockFeasibility(operator=blk.name, object_id=_subject(pbs[0], blk), clear=n, drawn=tried,
                                       freed_by=freed_by, fixed_by=fixed_by))
        blocking += [f for f in freed_by if f not in blocking]
    return FeasibilityReply(header=req.header, blocks=tuple(blocks), blocking=tuple(blocking),
                            seconds=round(time.perf_counter() - t0, 4))


def _violated(ev: Evaluator, q: Tensor) -> Tensor:
    """(M, O) bool: which obstacles of the static world (its ``names``; the table first) configurations
    q (M, 6) meet, by the robot-world test the optimiser uses (``Evaluator.static_terms``): solid
    spheres against every obstacle (with their floor radii against the table), the finger corner
    points against the table only. The objects' distances are taken only where the table is clear
    (about half of the IK branches fold the arm through it)."""
    r, margin = ev.robot, ev.c["robot_world"].margin_m
    C = r.centers(r.frames(q[:, None]))[:, 0]  # (M, N, 3)
    sol = ev.solid_mask
    v = torch.zeros(q.shape[0], len(ev.static.names), dtype=torch.bool, device=q.device)
    v[:, 0] = ~ev.floor_clear(C[:, None])
    ok = ~v[:, 0]
    if bool(ok.any()):
        d = ev.static.signed_distance(C[ok][:, sol]) - r.radii[sol][None, :, None]  # (m, Ns, O)
        w = (margin - d).amax(1) > 0
        w[:, 0] = False  # the table's verdict is floor_clear's
        v[ok] = w
    return v


def _block_verdict(ev: Evaluator, pb: Problem, blk: Block) -> tuple[Tensor, Tensor]:
    """For the draws of ``pb`` -> (clear (B,) bool: every keyframe of ``blk`` has an IK branch within
    the joint limits that meets nothing; freed (B, O) bool: every keyframe has a branch that meets
    nothing but obstacle o, which is not the table). Keyframe by keyframe, each tested only for the
    draws still in the running."""
    n_obs = len(ev.static.names)
    clear = torch.ones(pb.B, dtype=torch.bool, device=pb.device)
    freed = torch.ones(pb.B, n_obs, dtype=torch.bool, device=pb.device)
    freed[:, 0] = False
    with torch.no_grad():
        for _, fn in pb.keyframes[blk.kf_start : blk.kf_end]:
            live = torch.nonzero(clear | freed.any(-1))[:, 0]
            if len(live) == 0:
                break
            qs, valid = ik_all(ev.kin, fn(select(pb.params, live)))  # (n, 8, 6), (n, 8)
            v = torch.ones(len(live), 8, n_obs, dtype=torch.bool, device=pb.device)
            if bool(valid.any()):
                v[valid] = _violated(ev, qs[valid])
            count = v.sum(-1)  # (n, 8)
            clear[live] &= (count == 0).any(-1)
            only = (count == 1)[..., None] & v  # (n, 8, O): the one obstacle a branch meets
            freed[live] &= ((count == 0)[..., None] | only).any(1)
    return clear, freed & ~clear[:, None]


def _subject(pb: Problem, blk: Block) -> str:
    """The object a block handles: the picked one (``beaker_A:alpha``), or the held one a place or a
    drop puts down (``flask_A@stirrer:x``)."""
    keys = list(pb.params)[blk.params_start : blk.params_end]
    return keys[0].removeprefix("fixed:").split(":")[0].split("@")[0].split(">")[0] if keys else ""


def _near(scene: Scene, pb: Problem, blk: Block, candidates: set[str]) -> list[str]:
    """Those of ``candidates`` within NEAR_M (horizontally) of where the block works, the mean of its
    keyframes' TCP positions over the draws; nearest first."""
    xy = torch.stack([fn(pb.params)[:, :2, 3] for _, fn in pb.keyframes[blk.kf_start : blk.kf_end]]).mean((0, 1))
    x, y = float(xy[0]), float(xy[1])
    dist = sorted((math.hypot(o.pose.position_m[0] - x, o.pose.position_m[1] - y), o.id)
                  for o in (*scene.objects, *scene.equipment) if o.id in candidates)
    return [oid for d, oid in dist if d <= NEAR_M]
