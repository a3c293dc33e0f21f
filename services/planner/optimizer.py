"""The batched particle optimiser: IK-seeded keyframes, Adam on all costs, periodic satisfaction checks.

For B particles it optimises, jointly, the skeleton's continuous parameters (grasps, placements,
pour directions), the keyframe configurations Q (B, K, 6) and one free via configuration V per
long motion (B, S, 6). Every motion is the piecewise-linear joint path start -> via -> end; the
collision and upright costs are evaluated on ``samples_per_piece`` points of every piece, so the
keyframes and vias move to make the whole motion valid, not only its ends.

Every ``check_every`` steps (and before the first) the keyframes are projected onto their targets
by closed-form IK (the branch nearest the current Q), every constraint is checked, and the best
satisfying particles are re-checked on a dense path; the first that passes ends the search.

The costs and constraints are ``evaluator.Evaluator``'s; the settings are ``OptimizerCfg``
(``optimizer_cfg.py``, imported here so that callers of ``optimise`` find it beside it).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from services.planner.evaluator import CONSTRAINTS, Evaluator
from services.planner.optimizer_cfg import OptimizerCfg
from services.planner.problem import Params, Problem, batch_of, select
from services.planner.robot import RobotModel
from services.planner.seeding import condition_blocks, score_pool, seed_keyframes, seed_vias
from services.planner.world import WorldTensors

__all__ = ["OptimizerCfg", "Result", "optimise"]

METRIC_PARAMS = ("tz", "x", "y", "dx", "dy")
log = logging.getLogger("autochem.planner")


@dataclass
class Result:
    """Outcome of one attempt. ``index`` is the chosen particle (or -1); ``satisfied`` counts per
    constraint how many particles met it at the last check."""

    index: int
    P: Params
    Q: Tensor
    V: Tensor
    steps: int
    n_satisfied: int
    satisfied: dict[str, int]
    rejected: str = ""  # why the final check turned the last candidate down, if it did
    # the constraints the dense re-check found violated when it last turned every candidate down
    dense_rejected: str = ""


def optimise(
    pb: Problem,
    robot: RobotModel,
    static: WorldTensors,
    q_start: Tensor,
    cfg: OptimizerCfg,
    deadline: float | None = None,
    accept: Callable[[Result], str | None] | None = None,
) -> Result:
    """Run one attempt on the oversampled particles of ``pb`` (which holds cfg.oversample * B).

    ``accept`` is the final check of a candidate (dense trajectory, fcl): it returns None to take
    the particle or the reason it was rejected, and the next candidate is tried."""
    import time

    ev = Evaluator(pb, robot, static, q_start, cfg)
    B = cfg.particles
    # constrained sampler: the pool holds ``oversample * B`` particles. Its first B are seeded and
    # scored as drawn; where one of them meets every constraint they start the search, so a problem
    # whose draws already satisfy skips conditioning and scoring the whole pool. Otherwise the whole
    # pool is conditioned, scored, and the B with an IK solution at every keyframe and the lowest
    # initial cost start it.
    N = batch_of(pb.params)
    P0 = select(pb.params, torch.arange(min(B, N), device=pb.device))
    Q0, ok = seed_keyframes(ev, P0, pb.generator)
    V0 = seed_vias(ev, Q0)
    c0, found = score_pool(ev, P0, Q0, V0, ok)
    if not found:
        # no particle meets every constraint as drawn: condition the pool block by block on
        # keyframes clear of the static world (seeding.condition_blocks, which draws afresh where
        # a block is not). The test costs about 17 us per configuration on one core, and a pool of
        # 16 * B configurations (keyframes x branches) would make it most of a plan's time: hence
        # only when the draws fail.
        pb.params, _ = condition_blocks(ev, pb.params, pb.generator)
        Q0, ok = seed_keyframes(ev, pb.params, pb.generator, prefer_clear=True)
        V0 = seed_vias(ev, Q0)
        c0, _ = score_pool(ev, pb.params, Q0, V0, ok)
    order = torch.argsort(c0)[:B]
    P = {k: v.clone() for k, v in select(pb.params, order).items()}
    Q = Q0[order].clone()
    V = V0[order].clone()
    opt_names = [k for k in P if not k.startswith("fixed:")]
    for k in opt_names:
        P[k].requires_grad_(True)
    Q.requires_grad_(True)
    V.requires_grad_(True)
    groups = [{"params": [Q, V], "lr": cfg.lr_q}]
    metric = [P[k] for k in opt_names if k.rsplit(":", 1)[-1] in METRIC_PARAMS]
    angle = [P[k] for k in opt_names if k.rsplit(":", 1)[-1] not in METRIC_PARAMS]
    if metric:
        groups.append({"params": metric, "lr": cfg.lr_metric})
    if angle:
        groups.append({"params": angle, "lr": cfg.lr_angle})
    adam = torch.optim.Adam(groups)
    sat_counts = {c: 0 for c in CONSTRAINTS}
    rejected = dense_rejected = ""
    step = 0
    best_excess, best_step = math.inf, 0
    while True:
        if step % cfg.check_every == 0 or step == cfg.max_steps:
            with torch.no_grad():
                Qp, ik_ok = ev.project(P, Q)
                Q.data = torch.where(ik_ok[:, None, None], Qp, Q.data)
                total, viol = ev.evaluate(P, Q, V, cfg.samples_per_piece)
                sat = ik_ok.clone()
                sat_counts = {"ik": int(ik_ok.sum())}
                for name, v in viol.items():
                    good = v <= 0
                    sat_counts[name] = int(good.sum())
                    sat &= good
                cand = torch.nonzero(sat)[:, 0]
                over = torch.stack([v.clamp_min(0) for v in viol.values()]).sum(0)
                excess = float(torch.where(ik_ok, over, torch.full_like(over, math.inf)).min())
                if excess < 0.9 * best_excess:
                    best_excess, best_step = excess, step
                log.debug("step %d: %d satisfy all (least summed violation %.3g); per constraint %s", step, len(cand),
                          excess, sat_counts)
                if len(cand):
                    cand = cand[torch.argsort(total[cand])][: cfg.max_candidates]
                    Ps = select(P, cand)
                    _, vd = ev.evaluate(Ps, Q[cand], V[cand], cfg.dense_samples)
                    dense_ok = torch.stack([v <= 0 for v in vd.values()]).all(0)
                    if not bool(dense_ok.any()):
                        log.debug("step %d: the dense check failed every candidate: %s", step,
                                  {k: int((v <= 0).sum()) for k, v in vd.items()})
                        dense_rejected = ", ".join(k for k, v in vd.items() if not bool((v <= 0).all()))
                    for j in torch.nonzero(dense_ok)[:, 0].tolist():
                        res = Result(
                            int(cand[j]),
                            {k: v.detach() for k, v in P.items()},
                            Q.detach(),
                            V.detach(),
                            step,
                            int(sat.sum()),
                            sat_counts,
                        )
                        why = accept(res) if accept is not None else None
                        if why is None:
                            return res
                        log.debug("step %d: candidate %d rejected: %s", step, int(cand[j]), why)
                        rejected = why
            if step >= cfg.max_steps or (deadline is not None and time.perf_counter() > deadline):
                break
            if step - best_step >= cfg.stall_steps:
                log.debug("step %d: stalled (best summed violation %.3g since step %d)", step, best_excess, best_step)
                break
        adam.zero_grad(set_to_none=True)
        shift = float(torch.rand((), generator=pb.generator))
        total, _ = ev.evaluate(P, Q, V, cfg.samples_per_piece, shift)
        total.sum().backward()
        adam.step()
        with torch.no_grad():
            Q.data = torch.maximum(torch.minimum(Q.data, robot.kin.upper), robot.kin.lower)
            V.data = torch.maximum(torch.minimum(V.data, robot.kin.upper), robot.kin.lower)
            for k, (lo, hi) in pb.bounds.items():
                P[k].data.clamp_(lo, hi)
        step += 1
    return Result(-1, {k: v.detach() for k, v in P.items()}, Q.detach(), V.detach(), step, 0, sat_counts, rejected,
                  dense_rejected)
