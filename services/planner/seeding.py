"""Where the particles start: IK branches for the keyframes, via configurations for the motions,
block-wise conditioning of the pool, and its initial scoring.

Two facts about the FR5 shape this module (both measured on the benchmark scenes):
- Its two shoulder branches do not cover the grid alike. With j1 limited to +-175 deg, one
  branch reaches every cell with j1 in about (-0.5, 1.0) rad; the other reaches the right half
  only and wraps to the far end of j1's range on the left half. A keyframe chain that starts on
  the second branch and must end on the left sweeps j1 by about 5 rad while carrying. So the
  branches are chosen for the whole chain at once (a shortest path over the 8 branches of every
  keyframe), not keyframe by keyframe.
- A motion that changes branch (the elbow or the shoulder flips) passes through the straight
  arm. Its joint-space midpoint straightens the arm horizontally, sweeping the upper arm over the
  bench; a via with the upper arm raised toward vertical passes above everything. Particles get
  a mix of plain and raised vias, and the pool scoring keeps whichever is cheaper.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

from services.planner.evaluator import Evaluator
from services.planner.ik import ik_all
from services.planner.problem import Block, Params, PoseFn, batch_of, select

# the fraction of the way from the joint midpoint to the raised arm (j2 = -pi/2, j3 = 0) that a
# particle's vias start at, cycled over the particles
VIA_LIFTS = (0.0, 0.5, 1.0)
# the first keyframe's random branch choice, in radians of chain length: enough noise to spread
# the particles over branches whose chains are about as long, far too little to prefer a chain
# that is a radian longer
BRANCH_NOISE_RAD = 2.0
CLEAR_BONUS_RAD = 10.0
# fresh draws of a block's parameters for a particle whose block meets the static world
CONDITION_ROUNDS = 16
CONDITION_DRAWS = 512  # particles redrawn per round


def branch_chain(qs: Tensor, valid: Tensor, node_cost: Tensor) -> tuple[Tensor, Tensor]:
    """The IK branch of every keyframe minimising the summed ``node_cost`` of the chosen branches
    plus the summed L1 joint distance between consecutive keyframes.

    qs (B, K, 8, 6) rad, valid (B, K, 8), node_cost (B, K, 8) rad -> (branch (B, K) long, ok (B,)):
    ok is False where some keyframe has no valid branch."""
    B, K = qs.shape[:2]
    inf = torch.full((), math.inf, dtype=qs.dtype, device=qs.device)
    D = torch.where(valid[:, 0], node_cost[:, 0], inf)  # (B, 8): best chain cost ending in branch b
    back = []
    for k in range(1, K):
        step = (qs[:, k - 1, :, None] - qs[:, k, None]).abs().sum(-1)  # (B, 8 from, 8 to)
        tot = D[:, :, None] + step
        best, arg = tot.min(1)
        D = torch.where(valid[:, k], best + node_cost[:, k], inf)
        back.append(arg)
    ok = torch.isfinite(D).any(-1)
    b = D.argmin(-1)
    out = [b]
    for arg in reversed(back):
        b = arg.gather(1, b[:, None])[:, 0]
        out.append(b)
    return torch.stack(out[::-1], 1), ok


def seed_keyframes(ev: Evaluator, P: Params, gen: torch.Generator, prefer_clear: bool = False) -> tuple[Tensor, Tensor]:
    """IK-seeded keyframes -> (Q (B, K, 6), ok (B,)).

    The first keyframe's branch is the one nearest ``pb.seed_near`` or the start configuration
    (``pb.seed_from_start``), else random; the chain of branches is then the shortest in joint
    space (``branch_chain``). ``prefer_clear``: at every keyframe, branches whose arm clears the
    static world are preferred where there are any (half of the branches fold the arm through the
    table at a side grasp's low keyframes, others meet the equipment beside the grasp, and no
    gradient step changes a particle's branch)."""
    qs, valid = ik_all(ev.kin, ev.targets(P))  # (B, K, 8, 6)
    B, K = qs.shape[:2]
    near = ev.pb.seed_near if ev.pb.seed_near is not None else ev.q_start if ev.pb.seed_from_start else None
    if near is not None:
        # a fixed first branch: the rest of the chain follows it
        first = torch.where(_nearest(qs[:, 0], valid[:, 0], near), 0.0, math.inf).to(qs.dtype)
    else:
        first = BRANCH_NOISE_RAD * torch.rand(B, 8, generator=gen, dtype=qs.dtype).to(qs.device)
    cost = torch.cat([first[:, None], qs.new_zeros(B, K - 1, 8)], 1)
    if prefer_clear:
        clear = torch.zeros_like(cost)
        clear[valid] = world_clear(ev, qs[valid])
        cost = cost - CLEAR_BONUS_RAD * clear
    branch, ok = branch_chain(qs, valid, cost)
    Q = torch.gather(qs, 2, branch[..., None, None].expand(*branch.shape, 1, 6))[:, :, 0]
    return Q, ok


def _nearest(qs: Tensor, valid: Tensor, q: Tensor) -> Tensor:
    """(B, 8) bool: the valid branch of qs (B, 8, 6) nearest q (6,) in L1."""
    d = torch.where(valid, (qs - q).abs().sum(-1), torch.full((), math.inf, dtype=qs.dtype, device=qs.device))
    return torch.nn.functional.one_hot(d.argmin(-1), 8).bool()


def table_clear(ev: Evaluator, q: Tensor) -> Tensor:
    """(...,) float 1/0: every robot sphere is above the table top at configuration q (..., 6).
    Cheap (FK and a height test), so it can screen a whole particle pool."""
    with torch.no_grad():
        c = ev.robot.centers(ev.robot.frames(q))
        floor = ev.static.floor_z if ev.static.floor_z is not None else -math.inf
        return ((c[..., 2] - ev.robot.floor_radii).amin(-1) >= floor).to(q.dtype)


def world_clear(ev: Evaluator, q: Tensor) -> Tensor:
    """(...,) float 1/0: at configuration q (..., 6) no robot sphere meets the static world (the
    table top, the equipment, every object the plan leaves in place, grown by its margin), by the
    same test as the robot-world constraint (``Evaluator.static_terms``). FK and one distance
    test per configuration: cheap enough to screen every keyframe of a whole particle pool."""
    with torch.no_grad():
        C = ev.robot.centers(ev.robot.frames(q.reshape(-1, 1, 6)))  # (M, 1, N, 3)
        # the table first: about half of the IK branches fold the arm through it, and the height
        # test is a fraction of the objects' distances (the same verdict as static_terms alone)
        ok = ev.floor_clear(C)
        if bool(ok.any()):
            ok[ok.clone()] = ev.static_terms(C[ok])[1] <= 0
        return ok.reshape(q.shape[:-1]).to(q.dtype)


def condition_blocks(
    ev: Evaluator, P: Params, gen: torch.Generator, rounds: int = CONDITION_ROUNDS, per_round: int = CONDITION_DRAWS
) -> tuple[Params, int]:
    """Constrained initialisation, block by block in skeleton order (pick, pour, place, ...): up
    to ``rounds`` times, ``per_round`` particles whose block has a keyframe with no IK branch clear
    of the static world (``world_clear``) draw that block's parameters afresh, given their earlier
    blocks; the particles still not clear then take the block's parameters from a random particle
    whose block is. A block where no particle clears the static world is conditioned instead on
    clearing the table (``recombine_on_table``). -> (new params, particles changed).

    Measured (Transfer seed 4 of the benchmark, a beaker behind the stirrer): 13 of 2010 side
    grasps on a grid (alpha x yaw x height x branch) keep the tool off the stirrer, all within
    alpha 290-305 deg and at the top of the height range; none of the pool's 4096 plain draws did."""
    names = list(P)
    out = {k: v.clone() for k, v in P.items()}
    B = batch_of(P)
    dev = next(iter(P.values())).device
    changed = torch.zeros(B, dtype=torch.bool, device=dev)
    for blk in ev.pb.blocks:
        fns = [fn for _, fn in ev.pb.keyframes[blk.kf_start : blk.kf_end]]
        keys = [k for k in names[blk.params_start : blk.params_end] if k in ev.pb.samplers]
        if not fns or not keys:
            continue
        before = {k: out[k].clone() for k in keys}
        good = block_clear(ev, out, fns, torch.arange(B, device=dev))
        redrawn = torch.zeros_like(changed)
        for _ in range(rounds):
            bad = torch.nonzero(~good)[:, 0]
            if len(bad) == 0 or int(good.sum()) >= ev.cfg.particles:
                break
            bad = bad[torch.randperm(len(bad), generator=gen)[:per_round].to(dev)]
            for k in keys:
                out[k][bad] = ev.pb.samplers[k](len(bad))
            good[bad] = block_clear(ev, out, fns, bad)
            redrawn[bad] = True
        if not bool(good.any()):
            out.update(before)
            changed |= recombine_on_table(ev, out, blk, gen)
            continue
        changed |= redrawn | _copy_block(out, keys, good, gen)
    return out, int(changed.sum())


def block_clear(
    ev: Evaluator, P: Params, fns: list[PoseFn], idx: Tensor, test: Callable[[Evaluator, Tensor], Tensor] | None = None
) -> Tensor:
    """(len(idx),) bool: particles ``idx`` have, at every keyframe ``fns``, an IK branch that passes
    ``test`` (default ``world_clear``). Keyframe by keyframe, each tested only where the earlier ones
    passed, and only on valid branches."""
    test = test or world_clear
    Ps = select(P, idx)
    alive = torch.ones(len(idx), dtype=torch.bool, device=idx.device)
    for fn in fns:
        live = torch.nonzero(alive)[:, 0]
        if len(live) == 0:
            break
        qs, valid = ik_all(ev.kin, fn(select(Ps, live)))  # (n, 8, 6)
        ok = torch.zeros_like(valid)
        ok[valid] = test(ev, qs[valid]) > 0
        alive[live] = ok.any(-1)
    return alive


def recombine_on_table(ev: Evaluator, P: Params, blk: Block, gen: torch.Generator) -> Tensor:
    """In place: a particle whose block has a keyframe with no IK branch clear of the table takes
    the block's parameters from a random particle whose block has one. -> changed (B,) bool."""
    fns = [fn for _, fn in ev.pb.keyframes[blk.kf_start : blk.kf_end]]
    feas = block_clear(ev, P, fns, torch.arange(batch_of(P), device=next(iter(P.values())).device), table_clear)
    return _copy_block(P, list(P)[blk.params_start : blk.params_end], feas, gen)


def _copy_block(P: Params, keys: list[str], feas: Tensor, gen: torch.Generator) -> Tensor:
    """In place: every particle not ``feas`` takes all of ``keys`` from one random feasible
    particle (a block is never mixed from two donors). -> changed (B,) bool."""
    donors = torch.nonzero(feas)[:, 0]
    bad = torch.nonzero(~feas)[:, 0]
    changed = torch.zeros_like(feas)
    if len(donors) == 0 or len(bad) == 0:
        return changed
    src = donors[torch.randint(len(donors), (len(bad),), generator=gen).to(feas.device)]
    for k in keys:
        P[k][bad] = P[k][src]
    changed[bad] = True
    return changed


def raised_via(qa: Tensor, qb: Tensor, lift: Tensor | float, lower: Tensor, upper: Tensor) -> Tensor:
    """A via between qa and qb (..., 6): their joint midpoint with the upper arm moved ``lift`` of
    the way toward vertical (j2 -> -pi/2, j3 -> 0) and j4 changed so that j2 + j3 + j4, the
    wrist's pitch in the arm's plane, stays the midpoint's (a carried vessel stays as upright as
    at the midpoint). lift 0 is the plain midpoint. Clamped to the joint limits."""
    m = (qa + qb) / 2
    lift = torch.as_tensor(lift, dtype=m.dtype, device=m.device)
    j2 = m[..., 1] + lift * (-math.pi / 2 - m[..., 1])
    j3 = m[..., 2] * (1 - lift)
    j4 = m[..., 1] + m[..., 2] + m[..., 3] - j2 - j3
    v = torch.stack([m[..., 0], j2, j3, j4, m[..., 4], m[..., 5]], -1)
    return torch.maximum(torch.minimum(v, upper), lower)


def seed_vias(ev: Evaluator, Q: Tensor) -> Tensor:
    """Each motion's vias -> (B, S, 6): particle i starts at ``raised_via`` with lift
    VIA_LIFTS[i % len(VIA_LIFTS)]."""
    B = Q.shape[0]
    zeros = torch.zeros(B, ev.n_via, 6, dtype=Q.dtype, device=Q.device)
    lifts = torch.tensor(VIA_LIFTS, dtype=Q.dtype, device=Q.device)[torch.arange(B, device=Q.device) % len(VIA_LIFTS)]
    out = []
    for s in ev.pb.segments:
        k = ev.knots(s, Q, zeros)
        v = raised_via(k[:, 0], k[:, -1], lifts, ev.kin.lower, ev.kin.upper)
        out.append(v[:, None].expand(B, s.n_via, 6))
    return torch.cat(out, 1)


def score_pool(ev: Evaluator, P: Params, Q0: Tensor, V0: Tensor, ok: Tensor) -> tuple[Tensor, bool]:
    """Initial cost (N,) of every particle (inf: no IK at some keyframe, or not finite), and
    whether one of them meets every constraint."""
    with torch.no_grad():
        c, viol = ev.evaluate(P, Q0, V0, ev.cfg.samples_per_piece)
        good = ok & torch.isfinite(c)
        c0 = torch.where(good, c, torch.full_like(c, math.inf))
        return c0, bool((good & torch.stack([v <= 0 for v in viol.values()]).all(0)).any())
