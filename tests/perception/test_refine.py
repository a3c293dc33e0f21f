"""Joint corner reprojection refinement against hand-made views with exact corners.

The two cameras are the sim rig's (``models/camera_calibration.json``); the corners are the
exact pinhole projections of a tag at a known pose, optionally corrupted by a known amount.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from services.perception.calibration import load_calibration
from services.perception.detect import PoseCandidate, TagObservation, tag_object_points
from services.perception.fusion import FusedTag, FusionConfig, fuse_views, view_pose
from services.perception.geometry import axis_angle_R, inv_T, make_T, rot_angle_deg
from services.perception.refine import (
    HUBER_SIGMA,
    ViewCorners,
    _residuals_and_J,
    corner_rms_px,
    huber_cost,
    refine_pose,
    refine_upright,
)
from services.perception.tags import TagRegistry

ROOT = pathlib.Path(__file__).resolve().parents[2]
CAL = load_calibration(ROOT / "models" / "camera_calibration.json")
REG = TagRegistry()
OBJ = "beaker_A"
T_OBJ_TAG = REG.T_obj_tag(OBJ)
SIDE = REG.by_object[OBJ].side_m
CORNERS_OBJ = tag_object_points(SIDE) @ T_OBJ_TAG[:3, :3].T + T_OBJ_TAG[:3, 3]
# Upright on the table in front of both cameras, tag (object +x) turned 10 deg towards cam2.
T_TRUE = make_T(axis_angle_R((0, 0, 1), math.radians(-10)), (0.45, 0.03, 0.06))


def corners_base(T_base_obj: np.ndarray) -> np.ndarray:
    return CORNERS_OBJ @ T_base_obj[:3, :3].T + T_base_obj[:3, 3]


def view(cam: str, T_base_obj: np.ndarray, sigma_px: float = 1.0, noise_px: np.ndarray | None = None) -> ViewCorners:
    c = CAL.camera(cam)
    K, T_cam_base = c.intrinsics.K(), inv_T(c.T())
    pc = corners_base(T_base_obj) @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    n = pc[:, :2] / pc[:, 2:3]
    if noise_px is not None:
        n = n + noise_px / K[0, 0]
    return ViewCorners(cam, T_cam_base, n, float(K[0, 0]), sigma_px)


def perturbed(T: np.ndarray, dx_m: float, dyaw_deg: float) -> np.ndarray:
    R = axis_angle_R((0, 0, 1), math.radians(dyaw_deg)) @ T[:3, :3]
    return make_T(R, T[:3, 3] + np.array([dx_m, -dx_m, 0.0]))


def test_jacobian_matches_finite_differences() -> None:
    v = view("cam1", T_TRUE, sigma_px=0.5)
    pts = corners_base(T_TRUE) + 0.001
    dp = np.random.default_rng(0).normal(size=(4, 3, 3))
    r0, J = _residuals_and_J(pts, dp, v)
    h = 1e-7
    for k in range(3):
        r1, _ = _residuals_and_J(pts + h * dp[:, :, k], dp, v)
        assert J[:, k] == pytest.approx((r1 - r0) / h, rel=1e-4, abs=1e-3)


def test_huber_cost_by_hand() -> None:
    # corner residuals of length 0.5 (quadratic) and 3.0 (linear): 0.25 + 2 k 3 - k^2
    r = np.array([0.3, 0.4, 3.0, 0.0])
    assert huber_cost(r) == pytest.approx(0.25 + 2 * HUBER_SIGMA * 3.0 - HUBER_SIGMA**2)


@pytest.mark.parametrize("cams", [("cam1",), ("cam2",), ("cam1", "cam2")])
def test_upright_fit_recovers_the_pose_from_exact_corners(cams: tuple[str, ...]) -> None:
    views = tuple(view(c, T_TRUE) for c in cams)
    start = perturbed(T_TRUE, 0.003, 2.0)
    T = refine_upright(start, CORNERS_OBJ, views)
    assert np.linalg.norm(T[:3, 3] - T_TRUE[:3, 3]) < 1e-9
    assert rot_angle_deg(T[:3, :3], T_TRUE[:3, :3]) < 1e-7
    assert corner_rms_px(corners_base(T), views) < 1e-6
    with pytest.raises(ValueError, match="not upright"):
        refine_upright(make_T(axis_angle_R((1, 0, 0), 0.1), (0.45, 0, 0.06)), CORNERS_OBJ, views)


def test_six_dof_fit_recovers_a_tilted_tag() -> None:
    T_tag = make_T(axis_angle_R((1, 0.2, 0), math.radians(25)), (0, 0, 0)) @ T_TRUE @ T_OBJ_TAG
    T_obj = T_tag @ inv_T(T_OBJ_TAG)
    views = (view("cam1", T_obj), view("cam2", T_obj))
    start = make_T(axis_angle_R((0, 1, 1), math.radians(3)) @ T_tag[:3, :3], T_tag[:3, 3] + 0.004)
    T = refine_pose(start, SIDE, views)
    assert np.linalg.norm(T[:3, 3] - T_tag[:3, 3]) < 1e-9
    assert rot_angle_deg(T[:3, :3], T_tag[:3, :3]) < 1e-5  # acos's floor is about 1e-6 deg


def test_noisier_view_pulls_the_fit_less() -> None:
    # cam2's tag looks 0.8 px narrower (its left and right edges 0.4 px inwards), which a turn of
    # the tag explains; cam1's corners are exact. Within Huber's threshold at sigma 0.3 px.
    bad = np.array([[0.4, 0.0], [-0.4, 0.0], [-0.4, 0.0], [0.4, 0.0]])
    start = perturbed(T_TRUE, 0.001, 1.0)
    equal = refine_upright(start, CORNERS_OBJ, (view("cam1", T_TRUE, 0.3), view("cam2", T_TRUE, 0.3, bad)))
    weighted = refine_upright(start, CORNERS_OBJ, (view("cam1", T_TRUE, 0.3), view("cam2", T_TRUE, 1.5, bad)))
    e_equal = rot_angle_deg(equal[:3, :3], T_TRUE[:3, :3])
    e_weighted = rot_angle_deg(weighted[:3, :3], T_TRUE[:3, :3])
    assert e_equal > 0.05
    assert e_weighted < e_equal / 3


def test_one_wild_corner_is_held_by_huber() -> None:
    # One of the eight corners is 15 px off: least squares would follow it, Huber barely does.
    wild = np.zeros((4, 2))
    wild[2] = (15.0, -15.0)
    views = (view("cam1", T_TRUE, 0.3), view("cam2", T_TRUE, 0.3, wild))
    T = refine_upright(perturbed(T_TRUE, 0.002, 1.0), CORNERS_OBJ, views)
    assert np.linalg.norm(T[:3, 3] - T_TRUE[:3, 3]) < 0.5e-3
    assert rot_angle_deg(T[:3, :3], T_TRUE[:3, :3]) < 0.5


def observation(cam: str, T_base_obj: np.ndarray, dyaw_deg: float) -> TagObservation:
    """A detection with exact corners but a PnP pose turned by ``dyaw_deg`` about base z."""
    c = CAL.camera(cam)
    K, T_cam_base = c.intrinsics.K(), inv_T(c.T())
    pc = corners_base(T_base_obj) @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    px = (pc / pc[:, 2:3]) @ K.T
    T_tag = perturbed(T_base_obj, 0.0, dyaw_deg) @ T_OBJ_TAG
    T_cam_tag = T_cam_base @ T_tag
    cand = PoseCandidate(T_cam_tag, 0.1, "ippe_square")
    d = float(np.linalg.norm(T_cam_tag[:3, 3]))
    return TagObservation(REG.by_object[OBJ].tag_id, cam, px[:, :2], T_cam_tag, d, 0.1, "ippe_square", (cand,), SIDE)


def test_reprojection_fusion_corrects_both_views_rotations() -> None:
    # Both PnP rotations are 3 deg off (opposite ways) and the SLERP lands between them; the
    # joint fit to the exact corners lands on the truth. eq2 keeps SLERP's answer.
    T_tag_true = T_TRUE @ T_OBJ_TAG
    views = []
    for cam, dyaw in (("cam1", 3.0), ("cam2", -2.0)):
        c = CAL.camera(cam)
        views.append(view_pose(observation(cam, T_TRUE, dyaw), c.T(), c.intrinsics.K(), c.intrinsics.D()))
    rep = fuse_views(views, FusionConfig(method="reprojection"))
    eq2 = fuse_views(views, FusionConfig(method="eq2"))
    assert isinstance(rep, FusedTag) and isinstance(eq2, FusedTag)
    assert rep.method == "reprojection" and len(rep.views) == 2
    assert rot_angle_deg(rep.T_base_tag[:3, :3], T_tag_true[:3, :3]) < 1e-6
    assert np.linalg.norm(rep.T_base_tag[:3, 3] - T_tag_true[:3, 3]) < 1e-9
    assert rot_angle_deg(eq2.T_base_tag[:3, :3], T_tag_true[:3, :3]) > 0.3
