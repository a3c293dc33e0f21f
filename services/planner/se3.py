"""Small batched SE(3)/SO(3) helpers in torch. Matrices are homogeneous ``(..., 4, 4)``.

Quaternions are (w, x, y, z), as in ``schemas.base.Pose``; the quaternion conversions are
pytorch_kinematics' (``pytorch_kinematics.transforms``, the same convention), kept here under the
names the planner uses.
"""

from __future__ import annotations

import pytorch_kinematics.transforms as pk_tf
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
    """Rodrigues rotation. axis: (..., 3) unit, theta: (...,) rad -> (..., 3, 3).

    Written out, not pytorch_kinematics' ``axis_and_angle_to_matrix_33``: that is the same matrix
    with other roundings, which move the planner's pour end by about 1e-5 deg, enough to change
    ``pivot_path``'s step count (tests/planner/test_planner.py, the pour test)."""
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
    """Quaternion (..., 4) (w, x, y, z), any nonzero length -> rotation (..., 3, 3)."""
    return pk_tf.quaternion_to_matrix(q_wxyz)


def R_to_quat(R: Tensor) -> Tensor:
    """Rotation (..., 3, 3) -> unit quaternion (..., 4) (w, x, y, z) with w >= 0."""
    q = pk_tf.matrix_to_quaternion(R)
    return pk_tf.standardize_quaternion(q / q.norm(dim=-1, keepdim=True))


def rotation_angle(Ra: Tensor, Rb: Tensor) -> Tensor:
    """Geodesic angle (rad) between rotations (..., 3, 3) -> (...,)."""
    tr = (Ra.transpose(-1, -2) @ Rb).diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.arccos(((tr - 1) / 2).clamp(-1.0, 1.0))


def wrap_to_pi(x: Tensor) -> Tensor:
    """Angles to [-pi, pi)."""
    return torch.remainder(x + torch.pi, 2 * torch.pi) - torch.pi
