"""A broad phase for the self-collision test: sphere pairs grouped by cluster pairs.

The dense test gathers every one of the robot's ~300 checked sphere pairs at every waypoint of
every particle, and measured 46 % of a cost evaluation (Transfer, 256 particles, 2 cores). Here
the spheres of each body are grouped into clusters of a few neighbours (rigid together: they hang
from one frame), each bounded by a sphere about the members' mean centre. Only the cluster pairs
whose bounds come within ``margin`` get their sphere pairs tested, and the result is the dense
test's for every pair that overlaps (pairs inside non-overlapping bounds cannot).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class PairClusters:
    """mean (Ncl, N): each cluster's row averages its member spheres' centres (a matrix, so that
    the cluster centres are one matmul); bound (Ncl,) m: the members' furthest reach from that
    mean; cl_pairs (L, 2) cluster index pairs; sphere_pairs (L, Mmax, 2) the checked sphere pairs
    of each cluster pair (padded by repeating its first) and pair_mask (L, Mmax)."""

    mean: Tensor
    bound: Tensor
    cl_pairs: Tensor
    sphere_pairs: Tensor
    pair_mask: Tensor


def cluster_pairs(frame: Tensor, center: Tensor, radius: Tensor, pairs: Tensor, size: int = 3) -> PairClusters:
    """Group spheres (frame (N,), center (N, 3) in their frame, radius (N,)) into clusters of at
    most ``size`` consecutive spheres of one frame, and the checked ``pairs`` (M, 2) by cluster pair.
    Built on the CPU, returned on ``center``'s device."""
    device = center.device
    frame, center, radius, pairs = frame.cpu(), center.cpu(), radius.cpu(), pairs.cpu()
    N = frame.shape[0]
    cluster = torch.empty(N, dtype=torch.long)
    groups: list[list[int]] = []
    for f in torch.unique(frame).tolist():
        idx = torch.nonzero(frame == f)[:, 0].tolist()
        for a in range(0, len(idx), size):
            groups.append(idx[a : a + size])
    mean = torch.zeros(len(groups), N, dtype=center.dtype)
    bound = torch.empty(len(groups), dtype=center.dtype)
    for c, g in enumerate(groups):
        cluster[g] = c
        mean[c, g] = 1.0 / len(g)
        mid = center[g].mean(0)
        bound[c] = ((center[g] - mid).norm(dim=-1) + radius[g]).max()
    key: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for i, j in pairs.tolist():
        key.setdefault((int(cluster[i]), int(cluster[j])), []).append((i, j))
    m = max((len(v) for v in key.values()), default=1)
    cl = list(key)
    sp = torch.tensor([v + [v[0]] * (m - len(v)) for v in key.values()], dtype=torch.long).reshape(len(cl), m, 2)
    mask = torch.tensor([[True] * len(v) + [False] * (m - len(v)) for v in key.values()]).reshape(len(cl), m)
    cl_pairs = torch.tensor(cl, dtype=torch.long).reshape(-1, 2)
    return PairClusters(*(t.to(device) for t in (mean, bound, cl_pairs, sp, mask)))


def overlapping_pairs(centers: Tensor, radii: Tensor, pc: PairClusters, margin_m: float) -> tuple[Tensor, Tensor, Tensor]:
    """The sphere pairs that overlap, found through the clusters (no gradient).

    centers (R, N, 3) m -> (row (A,), i (A,), j (A,)) long, and nothing is missed: a pair whose
    cluster bounds stay apart by more than ``margin_m`` cannot overlap by more than -margin_m.
    Squared distances and flat indices throughout: measured 3x faster than norms and 2-D
    gathers on the 1024-particle pool (43k configurations)."""
    with torch.no_grad():
        R, N = centers.shape[:2]
        cc = torch.matmul(pc.mean, centers)  # (R, Ncl, 3)
        d2 = ((cc[:, pc.cl_pairs[:, 0]] - cc[:, pc.cl_pairs[:, 1]]) ** 2).sum(-1)  # (R, L)
        lim = (pc.bound[pc.cl_pairs[:, 0]] + pc.bound[pc.cl_pairs[:, 1]] + margin_m).clamp_min(0)
        row, cp = (d2 < lim**2).nonzero(as_tuple=True)
        sp = pc.sphere_pairs[cp]  # (A', Mmax, 2)
        flat = centers.reshape(-1, 3)
        base = (row * N)[:, None]
        gap2 = ((flat[base + sp[..., 0]] - flat[base + sp[..., 1]]) ** 2).sum(-1)
        reach = radii[sp[..., 0]] + radii[sp[..., 1]] + margin_m
        hit = (gap2 < reach.clamp_min(0) ** 2) & pc.pair_mask[cp]
        a, m = hit.nonzero(as_tuple=True)
        return row[a], sp[a, m, 0], sp[a, m, 1]
