"""Collision geometry: the arm's sphere model, tool and held-object spheres, analytic SDFs.

Sphere frames are indexed 0..5 = link1..link6 (the frames ``ArmKinematics.link_poses`` returns),
6 = the flange, 7 = the TCP. Radii are the FR5 figures (shoulder 0.087, upper arm 7 spheres
0.059-0.088, forearm 7 spheres 0.053-0.076, wrists 0.065 and 0.053) inflated by ``INFLATE_M``.

Signed distances are negative inside. Box and cylinder frames are ``T_base_obj`` (..., 4, 4); a
cylinder's axis is its local z with the origin at its geometric centre (as in models/labware.json).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from models import load_tools

INFLATE_M = 0.005
FRAME_FLANGE, FRAME_TCP = 6, 7

# group ids name the rigid bodies: self-collision is checked between groups, never inside one
G_SHOULDER, G_UPPER, G_FORE, G_WRIST1, G_WRIST2, G_WRIST3, G_TOOL, G_HELD = range(8)
GROUP_NAMES = ("shoulder", "upper_arm", "forearm", "wrist1", "wrist2", "wrist3", "tool", "held_object")


@dataclass(frozen=True)
class Spheres:
    """N spheres fixed to frames. frame: (N,) int, center: (N, 3) m in that frame, radius: (N,) m,
    group: (N,) int body id (see ``GROUP_NAMES``)."""

    frame: Tensor
    center: Tensor
    radius: Tensor
    group: Tensor

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def cat(self, other: Spheres) -> Spheres:
        return Spheres(
            torch.cat([self.frame, other.frame]),
            torch.cat([self.center, other.center.to(self.center.dtype)]),
            torch.cat([self.radius, other.radius.to(self.radius.dtype)]),
            torch.cat([self.group, other.group]),
        )

    def to(self, dtype: torch.dtype, device: torch.device | str | None = None) -> Spheres:
        return Spheres(
            self.frame.to(device=device),
            self.center.to(dtype=dtype, device=device),
            self.radius.to(dtype=dtype, device=device),
            self.group.to(device=device),
        )


def _make(rows: list[tuple[int, float, float, float, float, int]], dtype: torch.dtype) -> Spheres:
    t = torch.tensor([r[1:5] for r in rows], dtype=dtype)
    return Spheres(
        torch.tensor([r[0] for r in rows], dtype=torch.long),
        t[:, :3],
        t[:, 3],
        torch.tensor([r[5] for r in rows], dtype=torch.long),
    )


def arm_spheres(dtype: torch.dtype = torch.float32, inflate_m: float = INFLATE_M) -> Spheres:
    """The arm's 18 spheres, inflated by ``inflate_m``."""
    rows: list[tuple[int, float, float, float, float, int]] = [(0, 0.0, 0.0, 0.12, 0.087, G_SHOULDER)]
    # upper arm: link 2 runs along its -x to the elbow (0.425 m), offset 0.138 along the j2 axis
    upper_r = (0.088, 0.070, 0.059, 0.059, 0.059, 0.065, 0.075)
    for i, r in enumerate(upper_r):
        rows.append((1, -0.425 * i / 6, 0.0, 0.138, r, G_UPPER))
    fore_r = (0.076, 0.060, 0.053, 0.053, 0.053, 0.053, 0.060)
    for i, r in enumerate(fore_r):
        rows.append((2, -0.39501 * i / 6, 0.0, 0.02, r, G_FORE))
    rows.append((3, 0.0, 0.0, 0.07, 0.065, G_WRIST1))
    rows.append((4, 0.0, 0.0, 0.06, 0.065, G_WRIST2))
    rows.append((5, 0.0, 0.0, 0.05, 0.053, G_WRIST3))
    s = _make(rows, dtype)
    return Spheres(s.frame, s.center, s.radius + inflate_m, s.group)


# The tools' bodies as the planner models them (flange frame, along +z). The fingers themselves are
# not modelled: they open around the grasped object, and the last FINGER_LEN_M before the TCP is free.
FINGER_LEN_M = {"two_finger": 0.05, "three_finger": 0.06, "suction": 0.01}
TOOL_BODY_RADIUS_M = {"two_finger": 0.045, "three_finger": 0.05, "suction": 0.025}


def tool_spheres(tool: str, dtype: torch.dtype = torch.float32, inflate_m: float = INFLATE_M) -> Spheres:
    """Spheres of a mounted tool's body in the flange frame ("" = bare flange: none). Raises
    ValueError listing the tools."""
    if tool == "":
        none = torch.zeros(0, dtype=torch.long)
        return Spheres(none, torch.zeros(0, 3, dtype=dtype), torch.zeros(0, dtype=dtype), none)
    tools = load_tools().tools
    if tool not in tools:
        raise ValueError(f"unknown tool {tool!r}; tools: {', '.join(sorted(tools))}")
    r = TOOL_BODY_RADIUS_M[tool]
    z_end = tools[tool].flange_to_tcp_m - FINGER_LEN_M[tool]
    # centres from r to z_end - r, spaced at most r apart so that the body has no gaps
    z0, z1 = r, max(r, z_end - r)
    n = max(2, math.ceil((z1 - z0) / r) + 1)
    rows = [(FRAME_FLANGE, 0.0, 0.0, z0 + (z1 - z0) * i / (n - 1), r, G_TOOL) for i in range(n)]
    s = _make(rows, dtype)
    return Spheres(s.frame, s.center, s.radius + inflate_m, s.group)


def sphere_centers(frames: Tensor, spheres: Spheres) -> Tensor:
    """World centres of spheres. frames: (..., 8, 4, 4) link1..6, flange, TCP -> (..., N, 3)."""
    T = frames[..., spheres.frame, :3, :]  # (..., N, 3, 4)
    return (T[..., :3] * spheres.center[:, None, :]).sum(-1) + T[..., 3]


def frames_from_links(link_poses: Tensor, T_link6_flange: Tensor, T_flange_tcp: Tensor) -> Tensor:
    """Append flange and TCP frames. link_poses: (..., 6, 4, 4) -> (..., 8, 4, 4)."""
    fl = link_poses[..., 5, :, :] @ T_link6_flange
    tcp = fl @ T_flange_tcp
    return torch.cat([link_poses, fl[..., None, :, :], tcp[..., None, :, :]], dim=-3)


def _to_local(points: Tensor, T_base_obj: Tensor) -> Tensor:
    """points: (..., P, 3), T_base_obj: (..., O, 4, 4) -> local coordinates (..., P, O, 3)."""
    R = T_base_obj[..., :3, :3]  # (..., O, 3, 3)
    t = T_base_obj[..., :3, 3]  # (..., O, 3)
    d = points[..., :, None, :] - t[..., None, :, :]  # (..., P, O, 3)
    # p_local = R^T d, written as a broadcast sum: far faster than batched 3x3 matmuls on CPU
    return (d[..., :, None] * R[..., None, :, :, :]).sum(-2)


def _safe_sqrt(x: Tensor, eps: float) -> Tensor:
    # exact above eps; below it (a point on an axis or inside a box) the value is ~0 and the
    # gradient is cut instead of becoming infinite
    return torch.sqrt(x.clamp_min(eps))


def sdf_box(points: Tensor, T_base_box: Tensor, half_m: Tensor, eps: float = 1e-20) -> Tensor:
    """Signed distance (m) from points to oriented boxes.

    points: (..., P, 3) base frame; T_base_box: (..., O, 4, 4); half_m: (..., O, 3) half extents.
    Returns (..., P, O), negative inside.
    """
    p = _to_local(points, T_base_box)
    q = p.abs() - half_m[..., None, :, :]
    qp = q.clamp_min(0.0)
    outside = _safe_sqrt((qp * qp).sum(-1), eps)
    inside = q.amax(-1).clamp_max(0.0)
    return outside + inside


def sdf_cylinder(points: Tensor, T_base_cyl: Tensor, radius_m: Tensor, height_m: Tensor, eps: float = 1e-20) -> Tensor:
    """Signed distance (m) from points to solid cylinders whose axis is their local z.

    points: (..., P, 3); T_base_cyl: (..., O, 4, 4); radius_m, height_m: (..., O).
    Returns (..., P, O), negative inside.
    """
    axis = T_base_cyl[..., :3, 2]  # (..., O, 3): only the axis matters for a cylinder
    t = T_base_cyl[..., :3, 3]
    d = points[..., :, None, :] - t[..., None, :, :]  # (..., P, O, 3)
    z = (d * axis[..., None, :, :]).sum(-1)
    r2 = ((d * d).sum(-1) - z * z).clamp_min(0.0)
    d_r = _safe_sqrt(r2, eps) - radius_m[..., None, :]
    d_z = z.abs() - height_m[..., None, :] / 2
    q = torch.stack([d_r, d_z], -1)
    qp = q.clamp_min(0.0)
    outside = _safe_sqrt((qp * qp).sum(-1), eps)
    inside = q.amax(-1).clamp_max(0.0)
    return outside + inside


def self_collision_pairs(spheres: Spheres, always_colliding: Tensor | None = None) -> Tensor:
    """Index pairs (M, 2) of spheres whose bodies may collide.

    Rules: never within one body; never between adjacent arm bodies (they share a joint); the tool
    and held object are not checked against the wrist bodies they hang from. ``always_colliding``
    (N, N) bool, when given, drops pairs that overlap in every configuration (structural contact).
    """
    g = spheres.group
    gi, gj = g[:, None], g[None, :]
    arm = (gi <= G_WRIST3) & (gj <= G_WRIST3)
    # bodies fewer than 3 joints apart sit within the 0.1021 m wrist offset of each other, less
    # than the sum of their (inflated) radii: the sphere model would flag them in ordinary poses
    ok = (gi < gj) & ~(arm & ((gj - gi) < 3))
    # likewise the forearm's wrist end (its last two spheres) against the wrist-2/3 bodies and tool
    near_wrist = (spheres.frame == 2) & (spheres.center[:, 0] < -0.3)
    ok &= ~(near_wrist[:, None] & (gj >= G_WRIST2) & (gj <= G_TOOL))
    attached = (gi >= G_WRIST2) & (gj >= G_TOOL)  # wrist2/wrist3/tool vs tool/held
    ok &= ~attached
    ok &= ~((gi == G_TOOL) & (gj == G_HELD))
    if always_colliding is not None:
        ok &= ~always_colliding
    return ok.nonzero()
