"""Rigid-transform helpers shared by the perception core (numpy, float64).

Conventions: a transform ``T_a_b`` is a (4, 4) homogeneous matrix mapping points in frame b to
frame a (``p_a = T_a_b @ p_b``). Quaternions are unit (w, x, y, z), the order of
``schemas.base.Pose`` and MuJoCo.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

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
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def R_to_quat(R: F64) -> F64:
    """Unit quaternion (w, x, y, z) with w >= 0 from a (3, 3) rotation (Shepperd's method)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def axis_angle_R(axis: F64 | tuple[float, float, float], angle_rad: float) -> F64:
    """(3, 3) rotation of ``angle_rad`` about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * (K @ K)


def rot_angle_deg(Ra: F64, Rb: F64) -> float:
    """Geodesic angle in degrees between two (3, 3) rotations: |log(Ra^T Rb)|."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def slerp(q1: F64, q2: F64, u: float) -> F64:
    """Spherical linear interpolation from q1 (u = 0) to q2 (u = 1), (w, x, y, z).

    q2 is flipped onto q1's hemisphere first, since q and -q are the same rotation and the
    short arc is the one meant. Near-parallel inputs fall back to normalised lerp.
    """
    a = np.asarray(q1, dtype=np.float64) / np.linalg.norm(q1)
    b = np.asarray(q2, dtype=np.float64) / np.linalg.norm(q2)
    d = float(a @ b)
    if d < 0.0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + u * (b - a)
        return q / np.linalg.norm(q)
    theta = math.acos(d)
    s = math.sin(theta)
    return (math.sin((1 - u) * theta) / s) * a + (math.sin(u * theta) / s) * b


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
