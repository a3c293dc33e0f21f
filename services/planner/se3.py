"""Small batched SE(3)/SO(3) helpers in torch. Matrices are homogeneous ``(..., 4, 4)``."""

from __future__ import annotations

import torch
from torch import Tensor


def rot_z(theta: Tensor) -> Tensor:
    """Rotation about z. theta: (...,) rad -> (..., 3, 3)."""
    c, s = torch.cos(theta), torch.sin(theta)
    z, o = torch.zeros_like(theta), torch.ones_like(theta)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(*theta.shape, 3, 3)


def rot_x(theta: Tensor) -> Tensor:
    """Rotation about x. theta: (...,) rad -> (..., 3, 3)."""
    c, s = torch.cos(theta), torch.sin(theta)
    z, o = torch.zeros_like(theta), torch.ones_like(theta)
    return torch.stack([o, z, z, z, c, -s, z, s, c], dim=-1).reshape(*theta.shape, 3, 3)


def rot_y(theta: Tensor) -> Tensor:
    """Rotation about y. theta: (...,) rad -> (..., 3, 3)."""
    c, s = torch.cos(theta), torch.sin(theta)
    z, o = torch.zeros_like(theta), torch.ones_like(theta)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).reshape(*theta.shape, 3, 3)


def axis_angle(axis: Tensor, theta: Tensor) -> Tensor:
    """Rodrigues rotation. axis: (..., 3) unit, theta: (...,) rad -> (..., 3, 3)."""
    k = axis
    K = torch.zeros(*k.shape[:-1], 3, 3, dtype=k.dtype, device=k.device)
    K[..., 0, 1], K[..., 0, 2] = -k[..., 2], k[..., 1]
    K[..., 1, 0], K[..., 1, 2] = k[..., 2], -k[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -k[..., 1], k[..., 0]
    eye = torch.eye(3, dtype=k.dtype, device=k.device).expand_as(K)
    s, c = torch.sin(theta)[..., None, None], torch.cos(theta)[..., None, None]
    return eye + s * K + (1 - c) * (K @ K)


def make_T(R: Tensor, p: Tensor) -> Tensor:
    """Homogeneous transform from R: (..., 3, 3) and p: (..., 3) -> (..., 4, 4)."""
    top = torch.cat([R, p[..., None]], dim=-1)
    bottom = torch.zeros(*R.shape[:-2], 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def inv_T(T: Tensor) -> Tensor:
    """Inverse of a rigid transform (..., 4, 4)."""
    R = T[..., :3, :3].transpose(-1, -2)
    return make_T(R, -(R @ T[..., :3, 3:4])[..., 0])


def trans(p: Tensor) -> Tensor:
    """Pure translation (..., 3) -> (..., 4, 4)."""
    eye = torch.eye(3, dtype=p.dtype, device=p.device).expand(*p.shape[:-1], 3, 3)
    return make_T(eye, p)


def quat_to_R(q_wxyz: Tensor) -> Tensor:
    """Unit quaternion (..., 4) (w, x, y, z) -> rotation (..., 3, 3)."""
    q = q_wxyz / q_wxyz.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def R_to_quat(R: Tensor) -> Tensor:
    """Rotation (..., 3, 3) -> unit quaternion (..., 4) (w, x, y, z) with w >= 0 (no gradient needed)."""
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = torch.stack(
        [
            torch.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            torch.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + 2 * m[..., 0, 0] - tr,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 + 2 * m[..., 1, 1] - tr,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 + 2 * m[..., 2, 2] - tr,
                ],
                -1,
            ),
        ],
        dim=-2,
    )
    # pick the numerically largest of the four standard forms
    diag = torch.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    idx = diag.argmax(-1)
    q = torch.gather(cands, -2, idx[..., None, None].expand(*idx.shape, 1, 4))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def rotation_angle(Ra: Tensor, Rb: Tensor) -> Tensor:
    """Geodesic angle (rad) between rotations (..., 3, 3) -> (...,)."""
    tr = (Ra.transpose(-1, -2) @ Rb).diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.arccos(((tr - 1) / 2).clamp(-1.0, 1.0))


def wrap_to_pi(x: Tensor) -> Tensor:
    """Angles to [-pi, pi)."""
    return torch.remainder(x + torch.pi, 2 * torch.pi) - torch.pi
