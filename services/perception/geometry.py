"""Rigid-transform helpers shared by the perception core (numpy, float64).

Conventions: a transform ``T_a_b`` is a (4, 4) homogeneous matrix mapping points in frame b to
frame a (``p_a = T_a_b @ p_b``). Quaternions are unit (w, x, y, z), the order of
``schemas.base.Pose`` and MuJoCo (scipy's ``Rotation`` is called with ``scalar_first=True``).
The rotation math is scipy's (``scipy.spatial.transform``); this module only fixes the conventions.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from schemas.base import Pose

F64 = NDArray[np.float64]


def make_T(R: F64, t: F64 | tuple[float, float, float]) -> F64:
    """(4, 4) transform from a (3, 3) rotation and a (3,) translation in m."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def inv_T(T: F64) -> F64:
    """Inverse of a rigid (4, 4) transform (uses R^T, not a general matrix inverse)."""
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def quat_to_R(q: F64 | tuple[float, ...]) -> F64:
    """(3, 3) rotation from a quaternion (w, x, y, z); the quaternion is normalised first."""
    return Rotation.from_quat(np.asarray(q, dtype=np.float64), scalar_first=True).as_matrix()


def R_to_quat(R: F64) -> F64:
    """Unit quaternion (w, x, y, z) with w >= 0 from a (3, 3) rotation."""
    q: F64 = Rotation.from_matrix(R).as_quat(canonical=True, scalar_first=True)
    return q


def axis_angle_R(axis: F64 | tuple[float, float, float], angle_rad: float) -> F64:
    """(3, 3) rotation of ``angle_rad`` about ``axis`` (any length but zero)."""
    k = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(k / np.linalg.norm(k) * angle_rad).as_matrix()


def rot_angle_deg(Ra: F64, Rb: F64) -> float:
    """Geodesic angle in degrees between two (3, 3) rotations: |log(Ra^T Rb)|."""
    return math.degrees(float((Rotation.from_matrix(Ra).inv() * Rotation.from_matrix(Rb)).magnitude()))


def slerp(q1: F64, q2: F64, u: float) -> F64:
    """Spherical linear interpolation from q1 (u = 0) to q2 (u = 1), (w, x, y, z), along the short
    arc (q and -q are the same rotation), returned on q1's hemisphere."""
    ends = Rotation.from_quat(np.stack([np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)]),
                              scalar_first=True)
    q: F64 = Slerp([0.0, 1.0], ends)(u).as_quat(scalar_first=True)
    return q if float(q @ np.asarray(q1, dtype=np.float64)) >= 0 else -q


def look_at_R_cv(position_m: F64 | tuple[float, ...], target_m: F64 | tuple[float, ...]) -> F64:
    """R_base_cam with OpenCV camera axes (x right, y down, z forward) for a camera at
    ``position_m`` looking at ``target_m``, with base +z as the world's up."""
    z = np.asarray(target_m, dtype=np.float64) - np.asarray(position_m, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at_R_cv: the camera looks straight up or down; 'right' is undefined")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def T_to_pose(T: F64, frame: str = "base") -> Pose:
    """A schemas Pose (position m, quaternion w, x, y, z) from a (4, 4) transform."""
    p = T[:3, 3]
    q = R_to_quat(T[:3, :3])
    return Pose(
        position_m=(float(p[0]), float(p[1]), float(p[2])),
        quat_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        frame=frame,
    )


def pose_to_T(pose: Pose) -> F64:
    """(4, 4) transform from a schemas Pose."""
    return make_T(quat_to_R(pose.quat_wxyz), pose.position_m)
