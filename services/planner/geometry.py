"""Collision geometry: the arm's sphere model, tool and held-object spheres, analytic SDFs.

Sphere frames are indexed 0..5 = link1..link6 (the frames ``ArmKinematics.link_poses`` returns),
6 = the flange, 7 = the TCP. Radii are the FR5 figures (shoulder 0.087, upper arm 7 spheres
0.059-0.088, forearm 7 spheres 0.053-0.076, wrists 0.065 and 0.053) inflated by ``INFLATE_M``, with
the upper arm's middle ones at 0.063 and five more spheres so that the model covers every geom of
the sim's arm and tools, fingers included (``tests/planner/test_coverage.py``).

Signed distances are negative inside. Box and cylinder frames are ``T_base_obj`` (..., 4, 4); a
cylinder's axis is its local z with the origin at its geometric centre (as in models/labware.json).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch
from torch import Tensor

from models import load_tools

INFLATE_M = 0.005
FRAME_FLANGE, FRAME_TCP = 6, 7

# group ids name the rigid bodies: self-collision is checked between groups, never inside one.
# G_GRIP is the part of a tool that touches what it grasps (finger links and pads at their open
# width, the suction cup): the planner lets it reach around or onto the grasp target, and nothing else.
# G_TIP are points at the corners of each finger: the grip spheres overshoot the pads by ~1 cm past
# their tips, too much to pick a stir bar off the table, so against the table top (a plane, which
# a box meets first with a corner) the fingers are measured by these points instead.
G_SHOULDER, G_UPPER, G_FORE, G_WRIST1, G_WRIST2, G_WRIST3, G_TOOL, G_HELD, G_GRIP, G_TIP = range(10)
GROUP_NAMES = ("shoulder", "upper_arm", "forearm", "wrist1", "wrist2", "wrist3", "tool", "held_object", "grip", "tip")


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

    @functools.cached_property
    def by_frame(self) -> tuple[tuple[tuple[int, Tensor], ...], Tensor]:
        """((frame, the indices of its spheres), ...) in frame order, and the permutation that puts
        spheres listed so back in their own order (computed once per model, for ``sphere_centers``)."""
        groups = tuple((f, torch.nonzero(self.frame == f)[:, 0]) for f in sorted(set(self.frame.tolist())))
        order = torch.cat([i for _, i in groups])
        back = torch.empty_like(order)
        back[order] = torch.arange(len(order), device=order.device)
        return groups, back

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
    """The arm's 23 spheres, inflated by ``inflate_m``: the FR5 figures, plus five that cover the
    joint housings of ``models/fr5.xml`` (the shoulder's along the j2 axis, the ends of the wrist
    capsules and link 6's flange edge; ``tests/planner/test_coverage.py`` checks the cover)."""
    rows: list[tuple[int, float, float, float, float, int]] = [
        (0, 0.0, 0.0, 0.12, 0.087, G_SHOULDER),
        (0, 0.0, 0.0, 0.19, 0.065, G_SHOULDER),
    ]
    # upper arm: link 2 runs along its -x to the elbow (0.425 m), offset 0.138 along the j2 axis
    upper_r = (0.088, 0.070, 0.063, 0.063, 0.063, 0.065, 0.075)
    for i, r in enumerate(upper_r):
        rows.append((1, -0.425 * i / 6, 0.0, 0.138, r, G_UPPER))
    rows += [(1, 0.0, 0.0, 0.07, 0.065, G_UPPER), (1, 0.0, 0.0, 0.2, 0.065, G_UPPER)]  # shoulder housing on j2
    fore_r = (0.076, 0.060, 0.053, 0.053, 0.053, 0.053, 0.060)
    for i, r in enumerate(fore_r):
        rows.append((2, -0.39501 * i / 6, 0.0, 0.02, r, G_FORE))
    rows.append((3, 0.0, 0.0, 0.07, 0.065, G_WRIST1))
    rows.append((3, 0.0, 0.0, 0.13, 0.045, G_WRIST1))
    rows.append((4, 0.0, 0.0, 0.06, 0.065, G_WRIST2))
    rows.append((4, 0.0, 0.0, 0.09, 0.045, G_WRIST2))
    rows.append((5, 0.0, 0.0, 0.05, 0.053, G_WRIST3))
    rows.append((5, 0.0, 0.0, 0.085, 0.045, G_WRIST3))
    s = _make(rows, dtype)
    return Spheres(s.frame, s.center, s.radius + inflate_m, s.group)


# The tools as the planner models them, in the flange frame (the tool points along +z), matching
# the bodies the sim builds (services/sim/tools.py; tests/planner/test_coverage.py checks the cover).
TOOL_HOUSING: dict[str, tuple[tuple[float, float, float, float], ...]] = {
    # a 0.11 x 0.05 x 0.075 m box from z 0.015 (its long side along the fingers' x): a 4 x 3 grid
    # in its middle plane, each sphere reaching the corners of its 27.5 x 50 x 25 mm cell
    # (r = |(13.75, 25, 12.5)| mm). Against 6 spheres of r 0.038 this halves the overshoot past
    # the flat sides (6 instead of 13 mm), which decided side grasps of the short beakers low
    # over the table (Transfer seed 0: every particle 7 mm into the table top)
    "two_finger": tuple((x, 0.0, z, 0.0312) for x in (-0.04125, -0.01375, 0.01375, 0.04125)
                        for z in (0.0275, 0.0525, 0.0775)),
    # a cylinder of r 0.05 from z 0.015 to 0.09
    "three_finger": ((0.0, 0.0, 0.035, 0.054), (0.0, 0.0, 0.07, 0.054)),
    # a 12 mm shaft
    "suction": ((0.0, 0.0, 0.025, 0.025), (0.0, 0.0, 0.055, 0.025), (0.0, 0.0, 0.085, 0.025)),
}
FINGER_ANGLES_RAD = {"two_finger": (0.0, math.pi), "three_finger": (0.0, 2 * math.pi / 3, 4 * math.pi / 3)}
PALM_BOTTOM_M = 0.09
"""Where the finger links leave the housing (flange z, m)."""
PAD_THICKNESS_M = 0.016
PAD_HALF_WIDTH_M = 0.012
PAD_BELOW_TCP_M = 0.025
"""A pad reaches this far past the TCP along the tool axis."""
FINGER_SPHERE_R = 0.022
TIP_INFLATE_M = 0.002
SUCTION_CUP = (0.0, 0.0, 0.11, 0.02)


def grip_rows(tool: str) -> list[tuple[float, float, float, float]]:
    """(x, y, z, r) in the flange frame of the spheres of a tool's gripping part: each finger
    (link and pad, opened to the tool's widest grip) as a column of spheres, or the suction cup."""
    tools = load_tools().tools
    if tool == "suction":
        return [SUCTION_CUP]
    t = tools[tool]
    rho = t.max_grip_width_m / 2 + PAD_THICKNESS_M / 2  # the pad's middle, fingers open
    z0, z1 = PALM_BOTTOM_M + 0.01, t.flange_to_tcp_m + PAD_BELOW_TCP_M - 0.015
    n = math.ceil((z1 - z0) / 0.025) + 1
    zs = [z0 + (z1 - z0) * i / (n - 1) for i in range(n)]
    return [(rho * math.cos(a), rho * math.sin(a), z, FINGER_SPHERE_R) for a in FINGER_ANGLES_RAD[tool] for z in zs]


def finger_corners(tool: str) -> list[tuple[float, float, float]]:
    """The 8 corners of each finger's bounding box (link and pad, fingers open), flange frame."""
    if tool not in FINGER_ANGLES_RAD:
        return []
    t = load_tools().tools[tool]
    rho, hw = t.max_grip_width_m / 2, PAD_HALF_WIDTH_M
    out = []
    for a in FINGER_ANGLES_RAD[tool]:
        c, s = math.cos(a), math.sin(a)
        for x in (rho, rho + PAD_THICKNESS_M):
            for y in (-hw, hw):
                for z in (PALM_BOTTOM_M, t.flange_to_tcp_m + PAD_BELOW_TCP_M):
                    out.append((c * x - s * y, s * x + c * y, z))
    return out


def tool_spheres(tool: str, dtype: torch.dtype = torch.float32, inflate_m: float = INFLATE_M) -> Spheres:
    """Spheres of a mounted tool in the flange frame ("" = bare flange: none): the housing
    (``G_TOOL``), the gripping part (``G_GRIP``) and its corner points (``G_TIP``, radius 0 before
    inflation). Raises ValueError listing the tools."""
    if tool == "":
        none = torch.zeros(0, dtype=torch.long)
        return Spheres(none, torch.zeros(0, 3, dtype=dtype), torch.zeros(0, dtype=dtype), none)
    if tool not in TOOL_HOUSING:
        raise ValueError(f"unknown tool {tool!r}; tools: {', '.join(sorted(TOOL_HOUSING))}")
    rows = [(FRAME_FLANGE, x, y, z, r, G_TOOL) for x, y, z, r in TOOL_HOUSING[tool]]
    rows += [(FRAME_FLANGE, x, y, z, r, G_GRIP) for x, y, z, r in grip_rows(tool)]
    s = _make(rows, dtype)
    body = Spheres(s.frame, s.center, s.radius + inflate_m, s.group)
    corners = finger_corners(tool)
    if not corners:
        return body
    # exact points of the model's own geometry: only the tracking error to allow for
    tips = _make([(FRAME_FLANGE, x, y, z, TIP_INFLATE_M, G_TIP) for x, y, z in corners], dtype)
    return body.cat(tips)


def sphere_centers(frames: Tensor, spheres: Spheres) -> Tensor:
    """World centres of spheres. frames: (..., 8, 4, 4) link1..6, flange, TCP -> (..., N, 3).

    One matrix product per frame over that frame's spheres, then the spheres put back in order:
    measured 3.7x faster on one core (20k configurations x 60 spheres: 37 against 134 ms) than
    gathering a 3x4 transform per sphere."""
    groups, back = spheres.by_frame
    parts = []
    for f, mine in groups:
        T = frames[..., f, :3, :]
        parts.append(T[..., :3] @ spheres.center[mine].to(T.dtype).T + T[..., 3:])  # (..., 3, n_f)
    return torch.cat(parts, -1)[..., back].transpose(-1, -2)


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
    ok &= ~(near_wrist[:, None] & (gj >= G_WRIST2))
    attached = (gi >= G_WRIST2) & (gj >= G_TOOL)  # wrist2/wrist3/tool/held vs tool/held/grip
    ok &= ~attached
    ok &= (gi != G_TIP) & (gj != G_TIP)  # corner points inside the grip spheres: the table top only
    if always_colliding is not None:
        ok &= ~always_colliding
    return ok.nonzero()
