"""Pose refinement by the joint corner reprojection error of every view of one tag.

Each view contributes the four detected corners of the tag, undistorted to normalised image
coordinates, and the camera's fixed extrinsic. The refined pose minimises

    sum over views v, corners i of  rho(|f_v / sigma_v * (pi(T_cam_base_v @ p_i(x)) - n_vi)|^2)

where ``pi`` is the pinhole projection, ``p_i(x)`` the corner in base under the parameters x,
``f_v`` the focal length (so the residual is in pixels) and ``sigma_v`` the view's corner noise
(px), and rho is Huber's loss (``HUBER_SIGMA``), so one bad corner cannot drag the pose. Two models:

- ``refine_upright``: the object stands upright on a known support, so its pose is (x, y, yaw)
  with the centre's height fixed. Every corner of every
  view then constrains the three unknowns that matter; the yaw, which a small tag's PnP gets from
  its own foreshortening, comes from the positions of all eight corners.
- ``refine_pose``: the full 6-DoF tag pose, for a tag that does not satisfy the upright prior.

Both are Gauss-Newton with Levenberg damping and iteratively reweighted Huber weights; the
Jacobians are analytic. Neither raises on a bad start: each returns the best pose it reached,
never one worse than its start.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from services.perception.geometry import F64, axis_angle_R, make_T

HUBER_SIGMA = 1.345
"""Huber threshold on a corner's residual in units of its view's sigma, the textbook value (95 %
efficiency under Gaussian noise): a corner further off (a subpix corner pulled by the data bits,
several px) is fitted only linearly, so it cannot dominate the other seven. On the dev seeds
100-149, 1.0, 2.0, 4.0 and no Huber at all moved the fused medians by under 0.01 mm and 0.01 deg."""

MAX_ITERS = 20
STEP_TOL = 1e-8
"""A fit stops when no parameter moves more than this (m or rad): 10 nm, far below the noise."""


@dataclass(frozen=True)
class ViewCorners:
    """One camera's corner measurement of one tag.

    camera: its name; T_cam_base: (4, 4) base -> OpenCV camera frame; corners_n: (4, 2)
    undistorted normalised image coordinates of the corners (TL, TR, BR, BL); f_px: focal length
    in px (scales the residuals to pixels); sigma_px: this view's corner noise, px.
    """

    camera: str
    T_cam_base: F64
    corners_n: F64
    f_px: float
    sigma_px: float = 1.0


def _residuals_and_J(points: F64, dp: F64, view: ViewCorners) -> tuple[F64, F64]:
    """Residuals (8,) px / sigma of corners ``points`` (4, 3) in base, and their Jacobian (8, k)
    from ``dp`` (4, 3, k), the corners' derivatives by the k parameters."""
    R, t = view.T_cam_base[:3, :3], view.T_cam_base[:3, 3]
    pc = points @ R.T + t
    z = pc[:, 2:3]
    s = view.f_px / view.sigma_px
    r = s * (pc[:, :2] / z - view.corners_n)
    dn = np.zeros((4, 2, 3))
    dn[:, 0, 0] = dn[:, 1, 1] = 1.0 / z[:, 0]
    dn[:, :, 2] = -pc[:, :2] / z**2
    J = s * np.einsum("nab,bc,nck->nak", dn, R, dp)
    return r.reshape(-1), J.reshape(8, -1)


def _stack(points: F64, dp: F64, views: tuple[ViewCorners, ...]) -> tuple[F64, F64]:
    rs, Js = zip(*(_residuals_and_J(points, dp, v) for v in views), strict=True)
    return np.concatenate(rs), np.concatenate(Js)


def huber_cost(r: F64) -> float:
    """Sum of Huber's loss over corners of the weighted residual vector r (2N,), sigma^2."""
    e = np.linalg.norm(r.reshape(-1, 2), axis=1)
    return float(np.sum(np.where(e <= HUBER_SIGMA, e * e, 2 * HUBER_SIGMA * e - HUBER_SIGMA**2)))


def _huber_weights(r: F64) -> F64:
    e = np.linalg.norm(r.reshape(-1, 2), axis=1)
    w = np.where(e <= HUBER_SIGMA, 1.0, HUBER_SIGMA / np.maximum(e, 1e-12))
    return np.repeat(w, 2)


Model = Callable[[F64], tuple[F64, F64]]
"""Parameters x (k,) -> (corners (4, 3) in base, their derivatives (4, 3, k))."""


def _solve(f: Model, x0: F64, views: tuple[ViewCorners, ...]) -> tuple[F64, float]:
    """Levenberg-Marquardt with Huber weights from ``x0``; returns (x, cost)."""
    x = x0.copy()
    r, J = _stack(*f(x), views)
    cost = huber_cost(r)
    lam = 1e-3
    for _ in range(MAX_ITERS):
        w = _huber_weights(r)
        H = J.T @ (w[:, None] * J)
        g = J.T @ (w * r)
        step = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), -g)
        xn = x + step
        rn, Jn = _stack(*f(xn), views)
        cn = huber_cost(rn)
        if cn < cost:
            x, r, J, converged = xn, rn, Jn, cost - cn < 1e-8 * cost
            cost, lam = cn, max(lam / 10, 1e-9)
            if converged or float(np.abs(step).max()) < STEP_TOL:
                break
        else:
            lam *= 10
            if lam > 1e6:
                break
    return x, cost


def corner_rms_px(points: F64, views: tuple[ViewCorners, ...]) -> float:
    """RMS over views and corners of the reprojection error of ``points`` (4, 3) base, px
    (unweighted by sigma)."""
    errs = []
    for v in views:
        R, t = v.T_cam_base[:3, :3], v.T_cam_base[:3, 3]
        pc = points @ R.T + t
        errs.append(v.f_px * (pc[:, :2] / pc[:, 2:3] - v.corners_n))
    e = np.concatenate(errs)
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def refine_upright(T_base_obj: F64, corners_obj: F64, views: tuple[ViewCorners, ...]) -> F64:
    """The upright object pose (4, 4) that best explains every view's corners, its centre's
    height kept (the support prior fixes it; fitting it too, on the dev seeds 100-149, moved the
    fused median position error from 0.25 to 0.36 mm).

    T_base_obj: (4, 4) start, upright (z axis = base +z); corners_obj: (4, 3) the tag's corners
    in the object frame (TL, TR, BR, BL). Parameters: centre x, y (m) and yaw (rad).
    Raises ValueError if the start is not upright or no view is given.
    """
    if not views:
        raise ValueError("refine_upright: no views")
    if float(T_base_obj[2, 2]) < 1 - 1e-9:
        raise ValueError("refine_upright: the start pose is not upright")
    z0 = float(T_base_obj[2, 3])
    ez = np.array([0.0, 0.0, 1.0])

    def model(x: F64) -> tuple[F64, F64]:
        q = corners_obj @ axis_angle_R(ez, float(x[2])).T
        dp = np.zeros((4, 3, 3))
        dp[:, 0, 0] = dp[:, 1, 1] = 1.0
        dp[:, :, 2] = np.cross(ez, q)
        return q + np.array([x[0], x[1], z0]), dp

    yaw0 = math.atan2(float(T_base_obj[1, 0]), float(T_base_obj[0, 0]))
    x, _ = _solve(model, np.array([T_base_obj[0, 3], T_base_obj[1, 3], yaw0]), views)
    return make_T(axis_angle_R(ez, float(x[2])), (float(x[0]), float(x[1]), z0))


def refine_pose(T_base_tag: F64, side_m: float, views: tuple[ViewCorners, ...]) -> F64:
    """The 6-DoF tag pose (4, 4) that best explains every view's corners of a square tag of
    ``side_m`` (corners as ``detect.tag_object_points``), started from ``T_base_tag``.
    Raises ValueError if no view is given."""
    if not views:
        raise ValueError("refine_pose: no views")
    s = side_m / 2.0
    q = np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])
    R0, t0 = T_base_tag[:3, :3].copy(), T_base_tag[:3, 3].copy()

    def rot(w: F64) -> F64:
        a = float(np.linalg.norm(w))
        return np.eye(3) if a < 1e-15 else axis_angle_R(w / a, a)

    def model(x: F64) -> tuple[F64, F64]:
        # x = (translation (3,), rotation vector (3,) applied on the left of R0)
        R = rot(x[3:]) @ R0
        Rq = q @ R.T
        pts = Rq + t0 + x[:3]
        dp = np.zeros((4, 3, 6))
        dp[:, :, :3] = np.eye(3)
        # d(exp([w]x) R q)/dw at the current point, to first order: -[R q]x
        dp[:, :, 3:] = -np.stack([np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]]) for p in Rq])
        return pts, dp

    # The rotation Jacobian is exact at x = 0 only, so the start is moved to the solution and
    # the fit repeated: the last pass ends where its own Jacobian is exact.
    for _ in range(3):
        x, _ = _solve(model, np.zeros(6), views)
        R0, t0 = rot(x[3:]) @ R0, t0 + x[:3]
        if float(np.abs(x).max()) < STEP_TOL:
            break
    return make_T(R0, t0)
