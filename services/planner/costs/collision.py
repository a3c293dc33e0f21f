"""Sphere-based collision costs: self-collision, robot-world and held-object-world.

The world terms are evaluated sparsely: a cheap bounding-sphere test (no gradient) selects the
sphere-obstacle pairs within ``active_m`` of touching, and only those get the exact, differentiable
SDF. Pairs outside contribute exactly zero to the hinge cost, so the result equals the dense sum.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from services.planner.costs.broadphase import PairClusters, overlapping_pairs
from services.planner.geometry import sdf_box, sdf_cylinder
from services.planner.world import WorldTensors


def _per_particle(values: Tensor, batch_idx: Tensor, B: int, reduce: str, init: float) -> Tensor:
    out = values.new_full((B,), init)
    if values.numel() == 0:
        return out
    if reduce == "sum":
        return out.index_add(0, batch_idx, values)
    return out.scatter_reduce(0, batch_idx, values, reduce="amax", include_self=True)


@dataclass(frozen=True)
class SelfCollision:
    """sum over pairs of relu(r_i + r_j + margin - |c_i - c_j|)^2 (m^2).

    centers: (B, ..., N, 3) m, radii: (N,), pairs: (M, 2) long -> (B,).
    """

    name: str = "self_collision"
    weight: float = 1.0
    margin_m: float = 0.0

    def penetration(self, centers: Tensor, radii: Tensor, pairs: Tensor) -> Tensor:
        """(B, ..., M) overlap depth in m (positive = overlapping), dense."""
        ci, cj = centers[..., pairs[:, 0], :], centers[..., pairs[:, 1], :]
        d = torch.sqrt(((ci - cj) ** 2).sum(-1) + 1e-12)
        return radii[pairs[:, 0]] + radii[pairs[:, 1]] + self.margin_m - d

    def terms(self, centers: Tensor, radii: Tensor, pairs: Tensor) -> tuple[Tensor, Tensor]:
        """(cost (B,), worst overlap (B,)); only overlapping pairs enter the autograd graph."""
        B, M = centers.shape[0], pairs.shape[0]
        with torch.no_grad():
            pen = self.penetration(centers, radii, pairs)
            worst = pen.flatten(1).amax(1)
            row, m = (pen.reshape(-1, M) > 0).nonzero(as_tuple=True)
        if row.numel() == 0:
            return centers.new_zeros(B) + 0.0 * centers.sum(), worst
        flat = centers.reshape(-1, centers.shape[-2], 3)
        _, cost = self._overlap_cost(flat, radii, row, pairs[m, 0], pairs[m, 1], B)
        return cost, worst

    def clustered_terms(self, centers: Tensor, radii: Tensor, clusters: PairClusters) -> tuple[Tensor, Tensor]:
        """``terms`` through the broad phase (``broadphase.PairClusters`` of the pairs): the same
        cost; the worst overlap is exact where a pair overlaps and -1 mm (clear) elsewhere."""
        B, N = centers.shape[0], centers.shape[-2]
        flat = centers.reshape(-1, N, 3)
        row, i, j = overlapping_pairs(flat, radii, clusters, self.margin_m)
        if row.numel() == 0:
            return centers.new_zeros(B) + 0.0 * centers.sum(), centers.new_full((B,), -1e-3)
        p, cost = self._overlap_cost(flat, radii, row, i, j, B)
        return cost, _per_particle(p.detach(), row // (flat.shape[0] // B), B, "amax", -1e-3)

    def _overlap_cost(self, flat: Tensor, radii: Tensor, row: Tensor, i: Tensor, j: Tensor, B: int
                      ) -> tuple[Tensor, Tensor]:
        """The overlaps p (A,) of the sphere pairs (i, j) of configurations ``row`` of ``flat``
        (R, N, 3), and their summed squares per particle (B,), weighted (R is B times a whole number)."""
        d = torch.sqrt(((flat[row, i] - flat[row, j]) ** 2).sum(-1) + 1e-12)
        p = radii[i] + radii[j] + self.margin_m - d
        b = row // (flat.shape[0] // B)
        return p, self.weight * _per_particle(p.clamp_min(0) ** 2, b, B, "sum", 0.0)

    def __call__(self, centers: Tensor, radii: Tensor, pairs: Tensor) -> Tensor:
        return self.terms(centers, radii, pairs)[0]


@dataclass(frozen=True)
class WorldCollision:
    """sum over spheres and obstacles of relu(margin - (sdf(c) - r))^2 (m^2).

    centers: (B, ..., N, 3) m, radii: (N,), world: obstacles whose poses are shared by all
    particles -> (B,). ``terms`` also returns the worst penetration -(sdf - r) per particle (a
    value <= -active_m means nothing came within ``active_m``). The worst value is margin - (sdf - r):
    <= 0 when the constraint holds.
    """

    name: str = "robot_world"
    weight: float = 1.0
    margin_m: float = 0.0
    active_m: float = 0.02
    cyl_margin_m: float = 0.0  # extra clearance from cylinders (labware), see HeldObjectWorld

    def terms(
        self, centers: Tensor, radii: Tensor, world: WorldTensors, floor_radii: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """``floor_radii`` (N,), when given, replaces ``radii`` against the table top (floor_z)."""
        B = centers.shape[0]
        r = radii.expand(centers.shape[:-1])
        cost = centers.new_zeros(B)
        worst = centers.new_full((B,), -self.active_m)
        if world.floor_z is not None:
            rz = r if floor_radii is None else floor_radii.expand(centers.shape[:-1])
            dz = centers[..., 2] - rz - world.floor_z
            cost = cost + ((self.margin_m - dz).clamp_min(0) ** 2).flatten(1).sum(1)
            worst = torch.maximum(worst, (self.margin_m - dz).detach().flatten(1).amax(1))
        ob, oc = world.box_half.shape[0], world.cyl_radius.shape[0]
        if ob + oc == 0:
            return self.weight * cost, worst
        t = torch.cat([world.box_T[:, :3, 3], world.cyl_T[:, :3, 3]])
        bound = torch.cat([world.box_half.norm(dim=-1), torch.sqrt(world.cyl_radius**2 + (world.cyl_height / 2) ** 2)])
        P = centers.reshape(-1, 3)
        rf = r.reshape(-1)
        with torch.no_grad():
            near = torch.cdist(P, t) < (rf[:, None] + bound[None, :] + self.margin_m + self.active_m)
            idx = near.nonzero()
        if idx.numel() == 0:
            return self.weight * cost, worst
        pi, oi = idx[:, 0], idx[:, 1]
        pts = P[pi][:, None, :]
        d = pts.new_empty(len(pi))
        isbox = oi < ob
        if isbox.any():
            j = oi[isbox]
            d[isbox] = sdf_box(pts[isbox], world.box_T[j][:, None], world.box_half[j][:, None])[:, 0, 0]
        if (~isbox).any():
            j = oi[~isbox] - ob
            d[~isbox] = sdf_cylinder(
                pts[~isbox], world.cyl_T[j][:, None], world.cyl_radius[j][:, None], world.cyl_height[j][:, None]
            )[:, 0, 0]
        d = d - rf[pi] - torch.where(isbox, 0.0, self.cyl_margin_m)
        per_b = centers[0].numel() // 3
        b = pi // per_b
        cost = cost + _per_particle((self.margin_m - d).clamp_min(0) ** 2, b, B, "sum", 0.0)
        worst = torch.maximum(worst, _per_particle((self.margin_m - d).detach(), b, B, "amax", -self.active_m))
        return self.weight * cost, worst

    def floor_terms(self, centers: Tensor, radii: Tensor, floor_z: float) -> tuple[Tensor, Tensor]:
        """The table-top part of ``terms`` alone (for points that meet nothing else)."""
        v = self.margin_m - (centers[..., 2] - radii.expand(centers.shape[:-1]) - floor_z)
        return self.weight * (v.clamp_min(0) ** 2).flatten(1).sum(1), v.detach().flatten(1).amax(1)

    def dense_terms(self, centers: Tensor, radii: Tensor, world: WorldTensors) -> tuple[Tensor, Tensor]:
        """The same sums for obstacles whose poses differ per particle (batched poses)."""
        d = world.signed_distance(centers) - radii.expand(centers.shape[:-1])[..., None]
        if self.cyl_margin_m:
            ob = world.box_half.shape[-2]
            extra = torch.cat([d.new_zeros(ob), d.new_full((d.shape[-1] - ob,), self.cyl_margin_m)])
            d = d - extra
        return (
            self.weight * ((self.margin_m - d).clamp_min(0) ** 2).flatten(1).sum(1),
            (self.margin_m - d).detach().flatten(1).amax(1),
        )

    def __call__(self, centers: Tensor, radii: Tensor, world: WorldTensors) -> Tensor:
        return self.terms(centers, radii, world)[0]


@dataclass(frozen=True)
class HeldObjectWorld(WorldCollision):
    """The same penalty for the held object's spheres; its own obstacle is not in ``world``, and
    ``margin_m`` is negative so that resting on its support (touching) costs nothing.

    A held cylinder is modelled by spheres along its axis, which leave its rim edges up to
    (sqrt(2) - 1) r uncovered; ``cyl_margin_m`` (set to that gap by the optimiser) keeps the rims
    clear of other labware. Flat supports (table, equipment boxes) get no extra margin: an upright
    vessel meets them with its flat base, which the bottom sphere touches exactly."""

    name: str = "held_world"
    margin_m: float = -1e-3
