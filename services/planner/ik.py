"""Closed-form inverse kinematics of the FR5-like arm (a UR-type wrist-offset structure): 8 branches.

The chain in ``models/fr5.xml`` is exactly the standard-DH chain
``a = (0, a2, a3, 0, 0, 0)``, ``d = (d1, 0, 0, d4, d5, d6)``, ``alpha = (pi/2, 0, 0, pi/2, -pi/2, 0)``
with zero joint offsets; the DH parameters are read from the parsed chain, never typed in.
The TCP offset lies along joint 6's axis, so it simply lengthens ``d6``.

Branches are indexed ``b = 4*i1 + 2*i5 + i3`` (shoulder left/right, wrist up/down, elbow up/down).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from services.planner.kinematics import ArmKinematics
from services.planner.se3 import inv_T, make_T, rot_x, rot_z

N_BRANCHES = 8


def dh_params(kin: ArmKinematics) -> tuple[float, float, float, float, float, float]:
    """(d1, a2, a3, d4, d5, d6) in m, from the parsed chain (d6 includes the TCP offset)."""
    off = kin.offsets.double()
    d1 = float(off[1, 2, 3])
    a2 = float(off[2, 0, 3])
    a3 = float(off[3, 0, 3])
    d4 = float(off[4, 2, 3])
    d5 = float(off[5, 2, 3])
    d6 = float(off[6, 2, 3]) + kin.tcp_offset_m
    return d1, a2, a3, d4, d5, d6


def _dh(theta: Tensor, d: float, a: float, alpha: float) -> Tensor:
    """Standard DH transform Rz(theta) Tz(d) Tx(a) Rx(alpha). theta: (...,) -> (..., 4, 4)."""
    Rz = rot_z(theta)
    Rx = rot_x(torch.full_like(theta, alpha))
    p = torch.stack([a * torch.cos(theta), a * torch.sin(theta), torch.full_like(theta, d)], dim=-1)
    return make_T(Rz @ Rx, p)


def wrap_to_limits(q: Tensor, lower: Tensor, upper: Tensor) -> tuple[Tensor, Tensor]:
    """Shift each angle by a multiple of 2 pi into [lower, upper]. q: (..., 6) rad.

    Returns (q_wrapped, ok) where ok (...,) is True when every joint has a representative inside
    its limits (each FR5 range is narrower than 2 pi, so the representative is unique).
    """
    qw = lower + torch.remainder(q - lower, 2 * math.pi)
    return qw, (qw <= upper).all(-1)


def ik_all(kin: ArmKinematics, T_base_tcp: Tensor, tol: float = 1e-9) -> tuple[Tensor, Tensor]:
    """All 8 closed-form IK branches for TCP poses.

    T_base_tcp: (..., 4, 4) target TCP poses in the base frame.
    Returns q: (..., 8, 6) rad, wrapped into the joint limits, and valid: (..., 8) bool — the branch
    exists (no arccos out of range, wrist not singular) and lies inside the joint limits.
    Computation runs in float64 and is returned in ``T_base_tcp``'s dtype; not differentiable.
    """
    d1, a2, a3, d4, _d5, d6 = dh_params(kin)
    out_dtype = T_base_tcp.dtype
    T = T_base_tcp.detach().double()
    batch = T.shape[:-2]
    X, Y, Z, p = T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3]

    # shoulder: the wrist centre p05 lies at distance d4 from the plane of joints 2-4
    p05 = p - d6 * Z
    R = torch.sqrt(p05[..., 0] ** 2 + p05[..., 1] ** 2)
    psi = torch.atan2(p05[..., 1], p05[..., 0])
    ratio = d4 / R.clamp_min(1e-12)
    ok1 = ratio.abs() <= 1 + tol
    phi = torch.arcsin(ratio.clamp(-1, 1))
    th1 = torch.stack([psi + phi, psi + math.pi - phi], dim=-1)  # (..., 2)
    s1, c1 = torch.sin(th1), torch.cos(th1)

    # wrist: cos(th5) is the tool z-axis component along joint 2's axis
    pz1 = p[..., None, 0] * s1 - p[..., None, 1] * c1  # (..., 2)
    c5 = (pz1 - d4) / d6
    ok5 = c5.abs() <= 1 + tol
    a5 = torch.arccos(c5.clamp(-1, 1))
    th5 = torch.stack([a5, -a5], dim=-1)  # (..., 2, 2)
    s5 = torch.sin(th5)
    ok_sing = s5.abs() > 1e-9
    s5_safe = torch.where(ok_sing, s5, torch.ones_like(s5))
    xz1 = (X[..., None, 0] * s1 - X[..., None, 1] * c1)[..., None]
    yz1 = (Y[..., None, 0] * s1 - Y[..., None, 1] * c1)[..., None]
    th6 = torch.atan2(-yz1 / s5_safe, xz1 / s5_safe)  # (..., 2, 2)

    # planar 2R sub-problem for joints 2-3 in frame 1, after removing joints 1, 5, 6
    th1e = th1[..., :, None].expand_as(th5)
    T01 = _dh(th1e, d1, 0.0, math.pi / 2)
    T45 = _dh(th5, _d5, 0.0, -math.pi / 2)
    T56 = _dh(th6, d6, 0.0, 0.0)
    T14 = inv_T(T01) @ T[..., None, None, :, :] @ inv_T(T56) @ inv_T(T45)
    px, py = T14[..., 0, 3], T14[..., 1, 3]
    c3 = (px**2 + py**2 - a2**2 - a3**2) / (2 * a2 * a3)
    ok3 = c3.abs() <= 1 + tol
    a3ang = torch.arccos(c3.clamp(-1, 1))
    th3 = torch.stack([a3ang, -a3ang], dim=-1)  # (..., 2, 2, 2)
    pxe, pye = px[..., None], py[..., None]
    th2 = torch.atan2(pye, pxe) - torch.atan2(a3 * torch.sin(th3), a2 + a3 * torch.cos(th3))
    th234 = torch.atan2(T14[..., 1, 0], T14[..., 0, 0])[..., None]
    th4 = th234 - th2 - th3

    shape = (*batch, 2, 2, 2)
    q = torch.stack(
        [
            th1[..., :, None, None].expand(shape),
            th2,
            th3,
            th4,
            th5[..., None].expand(shape),
            th6[..., None].expand(shape),
        ],
        dim=-1,
    ).reshape(*batch, N_BRANCHES, 6)
    exists = (
        (ok1[..., None, None, None] & ok5[..., :, None, None] & ok_sing[..., None] & ok3[..., None])
        .expand(shape)
        .reshape(*batch, N_BRANCHES)
    )
    qw, in_lim = wrap_to_limits(q, kin.lower.double(), kin.upper.double())
    return qw.to(out_dtype), exists & in_lim
