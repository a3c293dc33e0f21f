"""Numeric inverse kinematics on the sim's own model (tests, benchmarks and scripted demos).

The planner has its own batched kinematics; this is a small damped-least-squares solver over
MuJoCo's FK of the ``flange`` site, enough to place the flange for a tool change or a grasp.
"""

from __future__ import annotations

import mujoco
import numpy as np

from models import FLANGE_SITE


def flange_pose(m: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Flange position (3,) m and rotation (3, 3) in the base frame for the current ``d.qpos``."""
    s = m.site(FLANGE_SITE).id
    return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy()


def solve_flange(
    m: mujoco.MjModel, q0: np.ndarray, pos_m: np.ndarray, R: np.ndarray, iters: int = 200, tol: float = 1e-7
) -> np.ndarray:
    """Arm joints (6,) rad putting the flange at ``pos_m`` with rotation ``R``; Newton steps from ``q0``.

    Raises ValueError when the pose is not reached to ``tol`` (unreachable or poor start).
    """
    d = mujoco.MjData(m)
    s = m.site(FLANGE_SITE).id
    q = np.array(q0, float)
    lo, hi = m.jnt_range[:6, 0], m.jnt_range[:6, 1]
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    err = np.inf
    for _ in range(iters):
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        p, Rc = d.site_xpos[s], d.site_xmat[s].reshape(3, 3)
        e_rot = 0.5 * (np.cross(Rc[:, 0], R[:, 0]) + np.cross(Rc[:, 1], R[:, 1]) + np.cross(Rc[:, 2], R[:, 2]))
        e = np.concatenate([pos_m - p, e_rot])
        err = float(np.linalg.norm(e))
        if err < tol:
            return q
        mujoco.mj_jacSite(m, d, jacp, jacr, s)
        J = np.vstack([jacp[:, :6], jacr[:, :6]])
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
        q = np.clip(q + dq, lo, hi)
    raise ValueError(f"IK did not converge: residual {err:.2e} for flange at {np.round(pos_m, 4).tolist()}")


def down_rotation(yaw_rad: float = 0.0) -> np.ndarray:
    """Flange rotation with +z pointing down (world -z) and x at ``yaw_rad`` from world x."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    x = np.array([c, s, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])
