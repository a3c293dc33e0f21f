"""Closed-form IK: every valid branch reproduces the pose; the generating q is among the branches."""

from __future__ import annotations

import math

import torch

from services.planner.ik import N_BRANCHES, ik_all, wrap_to_limits
from services.planner.kinematics import ArmKinematics
from services.planner.se3 import rotation_angle

torch.set_num_threads(1)


def _reachable_poses(kin: ArmKinematics, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, 6, generator=g, dtype=torch.float64)
    q = kin.lower + u * (kin.upper - kin.lower)
    return q, kin.tcp_pose(q)


def test_every_valid_branch_reproduces_the_pose() -> None:
    for tcp in (0.0, 0.15, 0.17):
        kin = ArmKinematics(tcp, dtype=torch.float64)
        q, T = _reachable_poses(kin, 500, seed=11)
        qs, valid = ik_all(kin, T)
        assert qs.shape == (500, N_BRANCHES, 6)
        Tr = kin.tcp_pose(qs)
        pos_err = (Tr[..., :3, 3] - T[:, None, :3, 3]).norm(dim=-1)
        rot_err = rotation_angle(Tr[..., :3, :3], T[:, None, :3, :3].expand_as(Tr[..., :3, :3]))
        assert valid.sum() > 500 * 2  # several branches per pose on average
        assert pos_err[valid].max() < 1e-6
        assert rot_err[valid].max() < 1e-6
        assert kin.within_limits(qs[valid]).all()


def test_generating_configuration_is_one_of_the_branches() -> None:
    kin = ArmKinematics(0.15, dtype=torch.float64)
    q, T = _reachable_poses(kin, 300, seed=12)
    qs, valid = ik_all(kin, T)
    d = (qs - q[:, None]).abs().amax(-1)
    d = torch.where(valid, d, torch.full_like(d, math.inf))
    # away from singular wrists the source configuration is recovered exactly
    assert (d.min(-1).values < 1e-6).float().mean() > 0.99


def test_unreachable_pose_has_no_branch() -> None:
    kin = ArmKinematics(0.15, dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64)
    T[:3, 3] = torch.tensor([2.0, 0.0, 0.3], dtype=torch.float64)  # 2 m away: beyond reach 0.82 + wrist
    _, valid = ik_all(kin, T)
    assert not valid.any()


def test_wrap_to_limits_shifts_by_two_pi() -> None:
    lo = torch.tensor([-3.0543, -4.6251, -2.8274, -4.6251, -3.0543, -3.0543], dtype=torch.float64)
    hi = torch.tensor([3.0543, 1.4835, 2.8274, 1.4835, 3.0543, 3.0543], dtype=torch.float64)
    q = torch.tensor([[3.0, 2.0, 0.0, 3.0, -3.0, 0.5]], dtype=torch.float64)
    qw, ok = wrap_to_limits(q, lo, hi)
    expect = torch.tensor([[3.0, 2.0 - 2 * math.pi, 0.0, 3.0 - 2 * math.pi, -3.0, 0.5]], dtype=torch.float64)
    assert torch.allclose(qw, expect) and bool(ok[0])
    _, ok2 = wrap_to_limits(torch.tensor([[3.1, 0, 0, 0, 0, 0]], dtype=torch.float64), lo, hi)
    assert not bool(ok2[0])  # 3.1 and 3.1 - 2 pi both fall outside +-3.0543
