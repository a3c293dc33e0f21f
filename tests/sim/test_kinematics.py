"""FK of models/fr5.xml (as MuJoCo compiles it inside the lab scene) against hand-multiplied
homogeneous transforms of the published FR5 joint facts, and pytorch-kinematics against MuJoCo."""

import math

import mujoco
import numpy as np
import pytest
import torch

from models import ARM_MJCF, FLANGE_SITE
from services.sim.lab import Lab

CONFIGS = [
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.536, -0.795, -1.972, -1.946, 1.571, -0.298),
    (1.0, -1.2, 1.9, -2.3, -1.57, 0.4),
    (-2.5, 0.7, -2.0, 1.2, 2.9, -3.0),
    (0.3, -3.9, 2.6, -4.4, -0.8, 1.7),
]


def rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    R = {"x": [[1, 0, 0], [0, c, -s], [0, s, c]], "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[axis]
    T = np.eye(4)
    T[:3, :3] = np.array(R, dtype=float)
    return T


def trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def fr5_flange(q: tuple[float, ...]) -> np.ndarray:
    """The published chain: each joint origin (xyz, rpy), then a rotation about local z by q_i."""
    origins = [
        trans(0, 0, 0),
        trans(0, 0, 0.152) @ rot("x", math.pi / 2),
        trans(-0.425, 0, 0),
        trans(-0.39501, 0, 0),
        trans(0, 0, 0.1021) @ rot("x", math.pi / 2),
        trans(0, 0, 0.102) @ rot("x", -math.pi / 2),
    ]
    T = np.eye(4)
    for o, qi in zip(origins, q, strict=True):
        T = T @ o @ rot("z", qi)
    return T @ trans(0, 0, 0.100)


@pytest.fixture(scope="module")
def lab() -> Lab:
    return Lab()


@pytest.mark.parametrize("q", CONFIGS)
def test_scene_fk_matches_hand_computed_fr5(lab: Lab, q: tuple[float, ...]) -> None:
    d = mujoco.MjData(lab.m)
    d.qpos[lab._arm_qadr] = q
    mujoco.mj_kinematics(lab.m, d)
    s = lab.m.site(FLANGE_SITE).id
    T = fr5_flange(q)
    assert np.max(np.abs(d.site_xpos[s] - T[:3, 3])) < 1e-6
    assert np.max(np.abs(d.site_xmat[s].reshape(3, 3) - T[:3, :3])) < 1e-6


def test_hand_chain_matches_known_zero_pose() -> None:
    # At q = 0 the arm lies along -x: x = -0.425 - 0.39501; j5's offset (0.1021) and the flange
    # (0.100) both point along world -y, j6's offset (0.102) along world -z from the shoulder (0.152).
    T = fr5_flange((0.0,) * 6)
    np.testing.assert_allclose(T[:3, 3], [-0.82001, -0.2021, 0.050], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0.0, -1.0, 0.0], atol=1e-9)


def test_pytorch_kinematics_agrees_with_mujoco_flange(lab: Lab) -> None:
    import pytorch_kinematics as pk
    import pytorch_kinematics.mjcf as pk_mjcf

    torch.set_num_threads(1)
    pk_mjcf.JOINT_TYPE_MAP = {int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()}  # DEPENDENCIES.md §8
    chain = pk.build_serial_chain_from_mjcf(ARM_MJCF.read_text(), FLANGE_SITE).to(dtype=torch.float64)
    q = torch.tensor(CONFIGS, dtype=torch.float64)
    T = chain.forward_kinematics(q).get_matrix().numpy()
    d = mujoco.MjData(lab.m)
    s = lab.m.site(FLANGE_SITE).id
    for k, qk in enumerate(CONFIGS):
        d.qpos[lab._arm_qadr] = qk
        mujoco.mj_kinematics(lab.m, d)
        assert np.max(np.abs(T[k, :3, 3] - d.site_xpos[s])) < 1e-6
        assert np.max(np.abs(T[k, :3, :3] - d.site_xmat[s].reshape(3, 3))) < 1e-6
