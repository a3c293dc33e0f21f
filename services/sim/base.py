"""Shared pieces of the ``Lab``: its config, its error type, and the state its parts share.

``Lab`` (``lab.py``) is assembled from ``EffectorsMixin`` (tools, grippers, welds; ``effectors.py``)
and ``ReadersMixin`` (typed state readers; ``readers.py``) over ``LabBase``, which declares the
attributes they share and holds the helpers they all use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from models import LabwareKind, ToolName
from schemas.base import Header, Pose
from services.sim import cameras
from services.sim.hotplate import HotplateConfig, HotplateModel
from services.sim.liquid import LiquidState
from services.sim.scale import ScaleConfig, ScaleModel
from services.sim.scene import SceneModel


class SimError(Exception):
    """A command the lab cannot take: ``code`` is a ``schemas.base.ErrorCode``."""

    def __init__(self, code: str, message: str, object_id: str | None = None) -> None:
        super().__init__(message)
        self.code, self.message, self.object_id = code, message, object_id


@dataclass(frozen=True)
class LabConfig:
    """The lab core's settings; the two devices document their own."""

    scale: ScaleConfig = field(default_factory=ScaleConfig)
    hotplate: HotplateConfig = field(default_factory=HotplateConfig)
    # s of sim time between device updates (grasp gate, liquid, scale, hotplate, stir bar), rounded
    # to whole physics steps (five of TIMESTEP_S at 0.01)
    device_dt_s: float = 0.01
    # a random scene is kept only when every tag is detected by at least one camera, as a lab
    # technician would turn the labels toward the cameras (``reset``)
    require_visible_tags: bool = True
    # N: the force on the grasp weld above which the held object slips out, as from real fingers,
    # instead of the weld fighting a contact (``EffectorsMixin._grip_limit``)
    grip_force_limit_n: float = 40.0
    # random draws ``reset`` tries for a scene with every tag visible before it raises
    max_draws: int = 60


def _as_int(v: object) -> int:
    if not isinstance(v, int):
        raise ValueError(f"expected an integer in the layout, got {v!r}")
    return v


def _as_float(v: object) -> float:
    if not isinstance(v, int | float):
        raise ValueError(f"expected a number in the layout, got {v!r}")
    return float(v)


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _pose(pos: np.ndarray, quat: np.ndarray) -> Pose:
    q = (float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3]))
    return Pose(position_m=_xyz(pos), quat_wxyz=q, frame="base")


class LabBase:
    """Attributes shared by the Lab's parts (set in ``Lab.__init__`` and ``Lab.reset``)."""

    config: LabConfig
    scene: SceneModel
    m: mujoco.MjModel
    d: mujoco.MjData
    intrinsics: cameras.Intrinsics
    camera_rate_hz: float
    liquid: LiquidState
    scale: ScaleModel
    hotplate: HotplateModel
    mounted: ToolName | None
    closed: bool
    suction_on: bool
    held: str | None
    slipped: list[str]
    bar_in: str | None
    _regrasp_blocked: bool
    _rig: cameras.CameraRig | None
    _eq: dict[str, int]
    _body: dict[str, int]
    _geom_obj: dict[int, str]
    _obj_geom: dict[str, int]
    _conaffinity0: np.ndarray
    _pads: dict[str, set[int]]
    _finger_pads: dict[str, list[int]]
    _finger_act: dict[str, list[int]]
    _finger_q: dict[str, list[int]]
    _tool_body: dict[str, int]
    _tcp_site: dict[str, int]
    _tcp_offset: dict[str, float]
    _spec: dict[str, LabwareKind]
    _flange: int
    _arm_qadr: np.ndarray
    _arm_vadr: np.ndarray
    _arm_act: np.ndarray
    _step_count: int
    _wall_mark: tuple[float, float]

    def vessel_on_plate(self) -> str | None:
        raise NotImplementedError

    def stirring(self) -> bool:
        raise NotImplementedError

    def _attach_here(self, eq_name: str) -> None:
        """Activate weld ``eq_name`` at the bodies' current relative pose (DEPENDENCIES.md §5)."""
        m, d = self.m, self.d
        e = self._eq[eq_name]
        b1, b2 = m.eq_obj1id[e], m.eq_obj2id[e]
        qi = np.zeros(4)
        mujoco.mju_negQuat(qi, d.xquat[b1])
        rp = np.zeros(3)
        mujoco.mju_rotVecQuat(rp, d.xpos[b2] - d.xpos[b1], qi)
        rq = np.zeros(4)
        mujoco.mju_mulQuat(rq, qi, d.xquat[b2])
        m.eq_data[e, 3:6] = rp
        m.eq_data[e, 6:10] = rq
        d.eq_active[e] = 1

    def _header(self) -> Header:
        return Header(stamp_ns=round(self.d.time * 1e9))
