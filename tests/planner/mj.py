"""Independent checks through MuJoCo's own kinematics of models/fr5.xml (not the planner's FK)."""

from __future__ import annotations

import mujoco
import numpy as np

from models import ARM_JOINTS, ARM_MJCF, FLANGE_SITE, load_tools
from schemas.base import Pose


class MjArm:
    """Flange and TCP poses T_base_* (4, 4) from MuJoCo's forward kinematics."""

    def __init__(self, tool: str) -> None:
        self.m = mujoco.MjModel.from_xml_path(str(ARM_MJCF))
        self.d = mujoco.MjData(self.m)
        self.adr = [self.m.jnt_qposadr[self.m.joint(j).id] for j in ARM_JOINTS]
        self.site = self.m.site(FLANGE_SITE).id
        self.tcp = load_tools().tools[tool].flange_to_tcp_m if tool else 0.0

    def T_flange(self, q: tuple[float, ...]) -> np.ndarray:
        self.d.qpos[self.adr] = q
        mujoco.mj_kinematics(self.m, self.d)
        T = np.eye(4)
        T[:3, :3] = self.d.site_xmat[self.site].reshape(3, 3)
        T[:3, 3] = self.d.site_xpos[self.site]
        return T

    def T_tcp(self, q: tuple[float, ...]) -> np.ndarray:
        T = self.T_flange(q)
        T[:3, 3] = T[:3, 3] + T[:3, 2] * self.tcp
        return T


def T_of(pose: Pose) -> np.ndarray:
    """(4, 4) from a schemas Pose, by the textbook quaternion formula."""
    w, x, y, z = pose.quat_wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, pose.position_m
    return T
