"""The sequential parameter-binding baseline, in the style of PDDLStream.

It binds the skeleton's blocks one after another: sample the block's parameters (the same
distributions as the batched planner's particles), solve IK (a random valid branch for the
block's first keyframe, the nearest valid branch after that), then plan each motion into and
inside the block (straight joint paths through the batched planner's via seeds: the midpoint,
then the upper arm raised half-way and fully; then randomly perturbed vias, ``motion_tries``
in all) and check it densely with the same constraint terms. A block whose
stream yields ``max_samples`` samples without a valid binding sends the search back to the first
block with fresh samples; after ``max_restarts`` such restarts the streams are exhausted (early
termination). Past the time budget it times out. Same scenes, kinematics, collision model and
final fcl check as the batched planner: only the search differs.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass
from typing import Literal

import torch

from schemas.perception import WorldState
from schemas.planner import CARRY_TILT_LIMIT_DEG, Goal
from services.planner.evaluator import Evaluator
from services.planner.ik import ik_all
from services.planner.optimizer import OptimizerCfg, Result
from services.planner.planner import build_trajectory
from services.planner.problem import Block, Params
from services.planner.robot import RobotModel
from services.planner.seeding import VIA_LIFTS, raised_via
from services.planner.skeletons import build_problem
from services.planner.verify import first_collision
from services.planner.world import build_world, scene_from_request

Status = Literal["success", "timeout", "early_termination"]


@dataclass(frozen=True)
class SequentialCfg:
    """The baseline's search (module docstring)."""

    # s of wall time before it times out (as ``PlanRequest.time_budget_s``'s default)
    budget_s: float = 60.0
    # samples a block's stream yields (drawn from the same samplers as the batched planner's
    # particles) before the search goes back to the first block
    max_samples: int = 50
    # returns to the first block, each with fresh samples, before the streams count as exhausted
    max_restarts: int = 20
    # straight joint paths tried per motion with a via: the batched planner's three via seeds
    # (``seeding.VIA_LIFTS``), then three of them with noise
    motion_tries: int = 6
    # rad: the std of the noise on every joint of those perturbed vias
    via_sigma_rad: float = 0.4
    # points per piece of the dense check of each motion: ``OptimizerCfg.dense_samples``'s density
    dense_samples: int = 40
    # deg: the carried vessel's largest tilt from upright (the paper's bound)
    max_tilt_deg: float = CARRY_TILT_LIMIT_DEG


@dataclass
class SequentialResult:
    status: Status
    time_s: float
    samples: int
    max_tilt_deg: float
    detail: str = ""


def plan_sequential(
    world: WorldState, goal: Goal, tool: str, q_start: tuple[float, ...], seed: int, cfg: SequentialCfg | None = None
) -> SequentialResult:
    """Plan by sequential binding; returns the status, the planning time and the carry's worst tilt.
    Raises RequestError for a World State that cannot be planned on (as the batched planner refuses)."""
    cfg = cfg or SequentialCfg()
    t0 = time.perf_counter()
    scene = scene_from_request(world, goal, tool)
    deadline = t0 + cfg.budget_s
    rng = random.Random(seed)
    robot = RobotModel.shared(tool)
    q0 = torch.tensor(q_start, dtype=robot.kin.dtype)
    ocfg = OptimizerCfg(max_tilt_deg=cfg.max_tilt_deg)
    samples = 0
    for restart in range(cfg.max_restarts + 1):
        pb = build_problem(scene, goal, tool, cfg.max_samples, seed=seed * 7919 + restart, dtype=robot.kin.dtype)
        static = build_world(scene, exclude=pb.moved, dtype=robot.kin.dtype)
        ev = Evaluator(pb, robot, static, q0, ocfg)
        names = list(pb.params)
        K = len(pb.keyframes)
        P: dict[str, torch.Tensor] = {}
        Q = torch.zeros(1, K, 6, dtype=robot.kin.dtype)
        V = torch.zeros(1, ev.n_via, 6, dtype=robot.kin.dtype)
        failed = ""
        for blk in pb.blocks:
            bound = False
            for n in range(cfg.max_samples):
                if time.perf_counter() > deadline:
                    return SequentialResult("timeout", cfg.budget_s, samples, math.nan, f"binding {blk.name}")
                samples += 1
                Pt = dict(P)
                for k in names[blk.params_start : blk.params_end]:
                    Pt[k] = pb.params[k][n : n + 1]
                ok, Qt, Vt = _bind(ev, blk, Pt, Q, V, rng, cfg)
                if ok:
                    P, Q, V, bound = Pt, Qt, Vt, True
                    break
            if not bound:
                failed = blk.name
                break
        if failed:
            continue
        res = Result(0, P, Q, V, 0, 1, {})
        traj = build_trajectory(ev, res, "")
        hit = traj.violation or first_collision(robot, scene, traj.waypoints)
        if hit is None:
            return SequentialResult("success", time.perf_counter() - t0, samples, traj.max_tilt_deg)
    return SequentialResult(
        "early_termination",
        time.perf_counter() - t0,
        samples,
        math.nan,
        f"streams exhausted after {cfg.max_restarts} restarts",
    )


def _bind(
    ev: Evaluator, blk: Block, P: Params, Q: torch.Tensor, V: torch.Tensor, rng: random.Random, cfg: SequentialCfg
) -> tuple[bool, torch.Tensor, torch.Tensor]:
    """Try one sample for a block: IK for its keyframes, then plan and check its motions."""
    pb = ev.pb
    kin = ev.kin
    with torch.no_grad():
        T = torch.stack([fn(P) for _, fn in pb.keyframes[blk.kf_start : blk.kf_end]], 1)
        qs, valid = ik_all(kin, T)  # (1, nk, 8, 6)
        Q = Q.clone()
        prev: torch.Tensor | None = None
        for j in range(qs.shape[1]):
            choices = [b for b in range(8) if bool(valid[0, j, b])]
            if not choices:
                return False, Q, V
            if prev is None:
                b = rng.choice(choices)
            else:
                last = prev
                b = min(choices, key=lambda c: float((qs[0, j, c] - last).abs().sum()))
            prev = qs[0, j, b]
            Q[0, blk.kf_start + j] = prev
        for reg in pb.regions[blk.reg_start : blk.reg_end]:
            xy = reg.xy(P)
            if float(((xy - xy.new_tensor(reg.center)).abs() - xy.new_tensor(reg.half)).max()) > 0:
                return False, Q, V
        V = V.clone()
        for si in range(blk.seg_start, blk.seg_end):
            s = pb.segments[si]
            vi = ev.via_index[si]
            done = False
            for attempt in range(cfg.motion_tries if s.n_via else 1):
                if s.n_via:
                    # the batched planner's via seeds (seeding.VIA_LIFTS), in turn, then with noise
                    k = ev.knots(s, Q, V)
                    lift = VIA_LIFTS[attempt % len(VIA_LIFTS)]
                    mid = raised_via(k[:, 0], k[:, -1], lift, kin.lower, kin.upper)
                    if attempt >= len(VIA_LIFTS):
                        g = torch.Generator().manual_seed(rng.randrange(2**31))
                        mid = mid + cfg.via_sigma_rad * torch.randn(mid.shape, generator=g, dtype=mid.dtype)
                    V[:, vi : vi + s.n_via] = mid[:, None]
                X = ev.path(s, Q, V, cfg.dense_samples)
                terms = ev.segment_terms(s, X, P)
                if all(float(v[0]) <= 0 for _, v in terms.values()):
                    done = True
                    break
            if not done:
                return False, Q, V
    return True, Q, V
