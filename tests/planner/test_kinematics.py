"""FK against hand-multiplied transforms of the published joint facts, MuJoCo and pytorch-kinematics."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from models import ARM_JOINTS, ARM_MJCF, FLANGE_SITE
from services.planner.kinematics import ArmKinematics, tcp_offset_of

torch.set_num_threads(1)


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _t(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _hand_fk(q: np.ndarray, tcp: float = 0.0) -> np.ndarray:
    """The header comment of models/fr5.xml, typed in: joint origins, rpy, axes all local z."""
    fixed = [
        np.eye(4),
        _t(z=0.152) @ _rx(math.pi / 2),
        _t(x=-0.425),
        _t(x=-0.39501),
        _t(z=0.1021) @ _rx(math.pi / 2),
        _t(z=0.102) @ _rx(-math.pi / 2),
    ]
    T = np.eye(4)
    for F, qi in zip(fixed, q, strict=True):
        T = T @ F @ _rz(float(qi))
    return T @ _t(z=0.100 + tcp)


def _random_q(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-math.pi, math.pi, size=(n, 6))


def test_fk_matches_hand_multiplied_facts() -> None:
    kin = ArmKinematics(0.0, dtype=torch.float64)
    q = _random_q(50, 1)
    T = kin.flange_pose(torch.tensor(q)).numpy()
    for i in range(len(q)):
        ref = _hand_fk(q[i])
        assert np.abs(T[i, :3, 3] - ref[:3, 3]).max() < 1e-6
        assert np.abs(T[i, :3, :3] - ref[:3, :3]).max() < 1e-6


def test_zero_pose_is_the_stretched_arm() -> None:
    # closed form at q = 0: x = a2 + a3 = -0.82001, y = -(d4 + d6), z = d1 - d5
    kin = ArmKinematics(0.0, dtype=torch.float64)
    p = kin.flange_pose(torch.zeros(6, dtype=torch.float64))[:3, 3].numpy()
    np.testing.assert_allclose(p, [-0.82001, -(0.1021 + 0.100), 0.152 - 0.102], atol=1e-7)


def test_tcp_adds_tool_offset_along_flange_z() -> None:
    tcp = tcp_offset_of("two_finger")
    assert tcp == pytest.approx(0.150)
    kin = ArmKinematics(tcp, dtype=torch.float64)
    q = _random_q(20, 2)
    T = kin.tcp_pose(torch.tensor(q)).numpy()
    for i in range(len(q)):
        # pytorch-kinematics parses the MJCF into float32, so offsets carry ~1e-8 m of rounding
        np.testing.assert_allclose(T[i], _hand_fk(q[i], tcp), atol=1e-7)


def test_fk_matches_mujoco_model() -> None:
    model = mujoco.MjModel.from_xml_path(str(ARM_MJCF))
    data = mujoco.MjData(model)
    adr = [model.jnt_qposadr[model.joint(j).id] for j in ARM_JOINTS]
    site = model.site(FLANGE_SITE).id
    kin = ArmKinematics(0.0, dtype=torch.float64)
    q = _random_q(30, 3)
    T = kin.flange_pose(torch.tensor(q)).numpy()
    for i in range(len(q)):
        data.qpos[adr] = q[i]
        mujoco.mj_kinematics(model, data)
        assert np.abs(T[i, :3, 3] - data.site_xpos[site]).max() < 1e-6
        assert np.abs(T[i, :3, :3] - data.site_xmat[site].reshape(3, 3)).max() < 1e-6


def test_limits_are_the_published_ones() -> None:
    kin = ArmKinematics(0.0, dtype=torch.float64)
    np.testing.assert_allclose(kin.lower.numpy(), [-3.0543, -4.6251, -2.8274, -4.6251, -3.0543, -3.0543])
    np.testing.assert_allclose(kin.upper.numpy(), [3.0543, 1.4835, 2.8274, 1.4835, 3.0543, 3.0543])


def test_batched_shapes_and_unknown_tool() -> None:
    kin = ArmKinematics(0.1)
    assert kin.link_poses(torch.zeros(3, 4, 6)).shape == (3, 4, 6, 4, 4)
    with pytest.raises(ValueError, match="two_finger"):
        tcp_offset_of("spatula")
    with pytest.raises(ValueError, match="6 joints"):
        kin.tcp_pose(torch.zeros(2, 5))
