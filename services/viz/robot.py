"""The FR5 arm as the viewer draws it: forward kinematics and per-link geometry from ``models/fr5.xml``.

MuJoCo compiles the same MJCF the sim simulates, so the drawn links are the simulated ones: each
link's pose in the base frame for a joint vector, and each geom (capsule or cylinder) in its link's
own frame. The planner's sphere model is the planner's own; what a viewer draws is the MJCF.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from models import ARM_JOINTS, ARM_MJCF, FLANGE_SITE

Vec3 = tuple[float, float, float]
QuatWxyz = tuple[float, float, float, float]


@dataclass(frozen=True)
class LinkGeom:
    """One geom in its link's frame: a capsule (``half_length_m`` of cylinder between two
    hemispheres) or a cylinder (``half_length_m`` half its height), axis along the geom's z."""

    name: str
    kind: Literal["capsule", "cylinder"]
    pos_m: Vec3
    quat_wxyz: QuatWxyz
    radius_m: float
    half_length_m: float


@dataclass(frozen=True)
class LinkPose:
    """T_base_link of one link body."""

    name: str
    pos_m: Vec3
    quat_wxyz: QuatWxyz


def _v3(a: np.ndarray) -> Vec3:
    return float(a[0]), float(a[1]), float(a[2])


def _q4(a: np.ndarray) -> QuatWxyz:
    return float(a[0]), float(a[1]), float(a[2]), float(a[3])


class ArmModel:
    """The compiled arm; ``link_poses`` is thread-safe (one MjData behind a lock)."""

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(ARM_MJCF))
        self._data = mujoco.MjData(self.model)
        self._lock = threading.Lock()
        m = self.model
        self.links: tuple[str, ...] = tuple(
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, m.nbody))
        self._qadr = [int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in ARM_JOINTS]
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, FLANGE_SITE)
        self.flange_link: str = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.site_bodyid[site]))
        self.flange_pos_m: Vec3 = _v3(m.site_pos[site])
        self.flange_quat_wxyz: QuatWxyz = _q4(m.site_quat[site])
        kinds = {int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder"}
        geoms: dict[str, list[LinkGeom]] = {name: [] for name in self.links}
        for g in range(m.ngeom):
            kind = kinds.get(int(m.geom_type[g]))
            if kind is None:
                raise ValueError(f"{ARM_MJCF}: geom {g} is neither a capsule nor a cylinder")
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
            geoms[body].append(LinkGeom(name=mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}",
                                        kind=kind,  # type: ignore[arg-type]
                                        pos_m=_v3(m.geom_pos[g]), quat_wxyz=_q4(m.geom_quat[g]),
                                        radius_m=float(m.geom_size[g][0]), half_length_m=float(m.geom_size[g][1])))
        self.geoms: dict[str, tuple[LinkGeom, ...]] = {k: tuple(v) for k, v in geoms.items()}

    def link_poses(self, q_rad: tuple[float, ...]) -> tuple[LinkPose, ...]:
        """T_base_link of every link (``fr5_base`` .. ``fr5_link6``) for joints j1..j6 (rad).
        Raises ValueError when ``q_rad`` does not hold 6 finite values."""
        if len(q_rad) != len(ARM_JOINTS) or not all(np.isfinite(q_rad)):
            raise ValueError(f"q_rad must hold {len(ARM_JOINTS)} finite joint angles, got {q_rad}")
        with self._lock:
            d = self._data
            for adr, q in zip(self._qadr, q_rad, strict=True):
                d.qpos[adr] = q
            mujoco.mj_kinematics(self.model, d)
            return tuple(LinkPose(name=name, pos_m=_v3(d.xpos[i]), quat_wxyz=_q4(d.xquat[i]))
                         for i, name in enumerate(self.links, start=1))


@functools.cache
def arm_model() -> ArmModel:
    """The one compiled arm of this process."""
    return ArmModel()
