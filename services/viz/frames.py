"""The frame tree the viewer draws, and the one stateful piece of the adapters: where each object is.

Objects come from the latest World State (``T_base_obj``). While the tool holds one
(``ToolState.held_object``), it rides on the ``tcp`` frame with the offset it had when the grasp
began; once released it stays where it was put down until the next World State says otherwise.
The World State is grounded only at procedure boundaries, so without this a carried vessel would
stand still in the 3D view while the arm moves it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from schemas.base import Pose
from schemas.perception import WorldState
from schemas.sim import ToolState

BASE = "base"
FLANGE = "flange"
TCP = "tcp"

Vec3 = tuple[float, float, float]
QuatWxyz = tuple[float, float, float, float]


def rotate(wxyz: Sequence[float], v: Sequence[float]) -> Vec3:
    """``v`` rotated by the unit quaternion ``wxyz`` (w, x, y, z)."""
    w, x, y, z = wxyz
    u = np.array([x, y, z], dtype=float)
    vv = np.asarray(v, dtype=float)
    r = vv + 2.0 * np.cross(u, np.cross(u, vv) + w * vv)
    return float(r[0]), float(r[1]), float(r[2])


def qmul(a: Sequence[float], b: Sequence[float]) -> QuatWxyz:
    """Hamilton product a * b of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def compose(a: Pose, b: Pose) -> Pose:
    """T_x_z = T_x_y (a) * T_y_z (b)."""
    t = np.add(a.position_m, rotate(a.quat_wxyz, b.position_m))
    return Pose(position_m=(float(t[0]), float(t[1]), float(t[2])), quat_wxyz=qmul(a.quat_wxyz, b.quat_wxyz),
                frame=a.frame)


def inverse(a: Pose) -> Pose:
    w, x, y, z = a.quat_wxyz
    qi = (w, -x, -y, -z)
    t = rotate(qi, a.position_m)
    return Pose(position_m=(-t[0], -t[1], -t[2]), quat_wxyz=qi)


class LabFrames:
    """Each object's parent frame and pose, from World States and tool states (module docstring)."""

    def __init__(self) -> None:
        self._base: dict[str, Pose] = {}
        self._held: tuple[str, Pose] | None = None  # (object id, T_tcp_obj)
        self.tool: ToolState | None = None

    def on_world(self, world: WorldState) -> None:
        """Take every object's pose from a newly grounded World State."""
        self._base = {o.id: o.pose for o in world.objects}
        if self._held is not None and self.tool is not None and self._held[0] in self._base:
            self._held = (self._held[0], compose(inverse(self.tool.T_base_tcp), self._base[self._held[0]]))

    def on_tool(self, tool: ToolState) -> None:
        """Attach the object the tool has just taken to ``tcp``; leave a released one where it is."""
        held = tool.held_object
        if self._held is not None and self._held[0] != held and self.tool is not None:
            oid, T_tcp_obj = self._held
            self._base[oid] = compose(self.tool.T_base_tcp, T_tcp_obj)
            self._held = None
        if held is not None and self._held is None and held in self._base:
            self._held = (held, compose(inverse(tool.T_base_tcp), self._base[held]))
        self.tool = tool

    def objects(self) -> dict[str, tuple[str, Pose]]:
        """Object id -> (parent frame, T_parent_obj)."""
        out: dict[str, tuple[str, Pose]] = {oid: (BASE, p) for oid, p in self._base.items()}
        if self._held is not None:
            out[self._held[0]] = (TCP, self._held[1])
        return out
