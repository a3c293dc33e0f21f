"""Fusion math against hand-computed values (paper eq. 2, SLERP, ray triangulation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.perception.fusion import (
    FusedTag,
    FusionConfig,
    FusionRejected,
    ViewPose,
    fuse_views,
    inverse_square_weights,
    resolve_pair,
    triangulate_rays,
)
from services.perception.geometry import R_to_quat, axis_angle_R, make_T, quat_to_R, rot_angle_deg, slerp


def _view(
    cam: str, t: tuple[float, float, float], R: np.ndarray, origin: tuple[float, float, float]
) -> ViewPose:
    T = make_T(R, t)
    o = np.asarray(origin, float)
    # Corner rays: from the origin through the tag centre (a degenerate but exact square of rays).
    corners = np.array([[-0.01, 0.01, 0], [0.01, 0.01, 0], [0.01, -0.01, 0], [-0.01, -0.01, 0]])
    pts = (R @ corners.T).T + np.asarray(t)
    rays = pts - o
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return ViewPose(cam, 7, T, float(np.linalg.norm(np.asarray(t) - o)), o, T[None], rays, 0.02)


def test_weights_match_eq2_by_hand() -> None:
    # d1 = 0.5 m, d2 = 1.0 m: d^-2 = 4 and 1, so W1 = 4 / (5 + 1e-6), W2 = 1 / (5 + 1e-6).
    w = inverse_square_weights([0.5, 1.0])
    assert w[0] == pytest.approx(4 / 5.000001, rel=1e-12)
    assert w[1] == pytest.approx(1 / 5.000001, rel=1e-12)
    assert w[0] / w[1] == pytest.approx(4.0)
    assert w.sum() == pytest.approx(1 - 1e-6 / 5.000001, rel=1e-12)
    with pytest.raises(ValueError):
        inverse_square_weights([0.5, 0.0])


def test_eq2_translation_and_slerp_by_hand() -> None:
    # Two views 10 mm apart along x, cameras at 0.5 m and 1.0 m; rotations 0 and 4 deg about z.
    a = _view("cam1", (0.5, 0.0, 0.0), np.eye(3), (0.5, 0.0, 0.5))
    b = _view("cam2", (0.51, 0.0, 0.0), axis_angle_R((0, 0, 1), math.radians(4)), (0.51, 1.0, 0.0))
    r = fuse_views([a, b], FusionConfig(method="eq2"))
    assert isinstance(r, FusedTag)
    W1, W2 = 4 / 5.000001, 1 / 5.000001
    assert r.weights == pytest.approx((W1, W2))
    assert r.T_base_tag[:3, 3] == pytest.approx([W1 * 0.5 + W2 * 0.51, 0, 0], abs=1e-12)
    # SLERP(q1, q2, W2) rotates by W2 * 4 deg about the same axis.
    assert rot_angle_deg(np.eye(3), r.T_base_tag[:3, :3]) == pytest.approx(W2 * 4, abs=1e-6)
    assert r.T_base_tag[1, 0] > 0  # about +z
    assert r.pos_disagreement_m == pytest.approx(0.01)


def test_slerp_midpoint_and_hemisphere() -> None:
    q1 = R_to_quat(np.eye(3))
    q2 = R_to_quat(axis_angle_R((1, 0, 0), math.radians(90)))
    mid = quat_to_R(slerp(q1, q2, 0.5))
    assert rot_angle_deg(mid, axis_angle_R((1, 0, 0), math.radians(45))) < 1e-9
    # -q2 is the same rotation; the short arc must still be taken.
    assert rot_angle_deg(quat_to_R(slerp(q1, -q2, 0.25)), axis_angle_R((1, 0, 0), math.radians(22.5))) < 1e-9


def test_single_view_is_used_directly() -> None:
    a = _view("cam2", (0.4, 0.1, 0.05), axis_angle_R((0, 0, 1), 0.3), (1, -0.5, 0.7))
    r = fuse_views([a])
    assert isinstance(r, FusedTag)
    assert r.cameras == ("cam2",) and r.method == "single"
    assert np.array_equal(r.T_base_tag, a.T_base_tag)
    assert r.ray_origin_m is not None and np.array_equal(r.ray_origin_m, a.cam_position_m)


def test_disagreeing_views_are_rejected_with_a_reason() -> None:
    a = _view("cam1", (0.5, 0.0, 0.0), np.eye(3), (1, 0.5, 0.7))
    far = _view("cam2", (0.52, 0.0, 0.0), np.eye(3), (1, -0.5, 0.7))
    r = fuse_views([a, far], FusionConfig(method="eq2"))
    assert isinstance(r, FusionRejected) and r.reason == "views_disagree_position"
    assert r.pos_disagreement_m == pytest.approx(0.02)
    assert "20.0 mm" in r.message
    turned = _view("cam2", (0.5, 0.0, 0.0), axis_angle_R((0, 1, 0), math.radians(12)), (1, -0.5, 0.7))
    r2 = fuse_views([a, turned], FusionConfig(method="eq2"))
    assert isinstance(r2, FusionRejected) and r2.reason == "views_disagree_rotation"
    assert r2.rot_disagreement_deg == pytest.approx(12.0)
    ok = _view("cam2", (0.505, 0.0, 0.0), axis_angle_R((0, 1, 0), math.radians(3)), (1, -0.5, 0.7))
    assert isinstance(fuse_views([a, ok], FusionConfig(method="eq2")), FusedTag)


def test_a_view_far_from_upright_is_set_aside_when_the_other_is_upright() -> None:
    up = axis_angle_R((1, 0, 0), math.pi / 2)  # the tag's y axis along the world's z: mounted upright
    a = _view("cam1", (0.5, 0.0, 0.0), up, (1, 0.5, 0.7))
    wrong = _view("cam2", (0.502, 0.0, 0.0), axis_angle_R((0, 1, 0), math.radians(100)) @ up, (1, -0.5, 0.7))
    r = fuse_views([a, wrong], FusionConfig(method="eq2"))
    assert isinstance(r, FusedTag) and r.method == "single" and r.cameras == ("cam1",) and r.set_aside == "cam2"
    assert np.array_equal(r.T_base_tag, a.T_base_tag)
    r = fuse_views([wrong, a], FusionConfig(method="eq2"))  # either order
    assert isinstance(r, FusedTag) and r.cameras == ("cam1",) and r.set_aside == "cam2"
    # without the prior, or with both views upright (turned 12 deg about the vertical), they are rejected
    assert isinstance(fuse_views([a, wrong], FusionConfig(method="eq2", upright_prior=False)), FusionRejected)
    turned = _view("cam2", (0.5, 0.0, 0.0), axis_angle_R((0, 0, 1), math.radians(12)) @ up, (1, -0.5, 0.7))
    r = fuse_views([a, turned], FusionConfig(method="eq2"))
    assert isinstance(r, FusionRejected) and r.reason == "views_disagree_rotation"
    # and views whose positions disagree are rejected whatever their rotations
    far = _view("cam2", (0.52, 0.0, 0.0), axis_angle_R((0, 1, 0), math.radians(100)) @ up, (1, -0.5, 0.7))
    r = fuse_views([a, far], FusionConfig(method="eq2"))
    assert isinstance(r, FusionRejected) and r.reason == "views_disagree_position"


def test_triangulate_rays_by_hand() -> None:
    # Rays along +x from (0,0,0) and along +y from (1,-1,0.002) pass 2 mm apart at x=1, y=0.
    p, gap = triangulate_rays(
        np.zeros(3), np.array([1.0, 0, 0]), np.array([1.0, -1, 0.002]), np.array([0, 1.0, 0])
    )
    assert p == pytest.approx([1.0, 0.0, 0.001])
    assert gap == pytest.approx(0.002)
    with pytest.raises(ValueError):
        triangulate_rays(np.zeros(3), np.array([1.0, 0, 0]), np.ones(3), np.array([1.0, 0, 0]))


def test_triangulate_recovers_the_point_from_wrong_depths() -> None:
    # Both PnP depths off by 3 cm along their rays: triangulation ignores depth, eq. 2 does not.
    true = np.array([0.45, 0.0, 0.05])
    o1, o2 = np.array([1.0, 0.45, 0.72]), np.array([1.0, -0.5, 0.72])
    views = []
    for cam, o in (("cam1", o1), ("cam2", o2)):
        u = (true - o) / np.linalg.norm(true - o)
        v = _view(cam, tuple(true), np.eye(3), tuple(o))
        T = v.T_base_tag.copy()
        T[:3, 3] = true + 0.03 * u
        views.append(ViewPose(cam, 7, T, v.distance_m + 0.03, o, T[None], v.corner_rays, 0.02))
    tri = fuse_views(views, FusionConfig(method="triangulate"))
    eq2 = fuse_views(views, FusionConfig(method="eq2", max_pos_disagreement_m=1.0))
    assert isinstance(tri, FusedTag) and isinstance(eq2, FusedTag)
    assert np.linalg.norm(tri.T_base_tag[:3, 3] - true) < 1e-9
    assert np.linalg.norm(eq2.T_base_tag[:3, 3] - true) > 0.02


def test_resolve_pair_picks_the_consistent_candidates() -> None:
    R_true = axis_angle_R((0, 0, 1), 0.2)
    mirror1, mirror2 = axis_angle_R((1, 0, 0), 0.5) @ R_true, axis_angle_R((0, 1, 0), -0.6) @ R_true
    t = (0.5, 0, 0)
    a = ViewPose(
        "cam1",
        3,
        make_T(mirror1, t),
        1.0,
        np.zeros(3),
        np.stack([make_T(mirror1, t), make_T(R_true, t)]),
        np.eye(3)[[0, 0, 0, 0]],
        0.03,
    )
    b = ViewPose(
        "cam2",
        3,
        make_T(R_true, t),
        1.0,
        np.ones(3),
        np.stack([make_T(R_true, t), make_T(mirror2, t)]),
        np.eye(3)[[0, 0, 0, 0]],
        0.03,
    )
    ra, rb = resolve_pair(a, b)
    assert rot_angle_deg(ra.T_base_tag[:3, :3], R_true) < 1e-9
    assert rot_angle_deg(rb.T_base_tag[:3, :3], R_true) < 1e-9


def test_config_rejects_unknown_method() -> None:
    with pytest.raises(ValueError, match="eq2, triangulate"):
        FusionConfig(method="average")  # type: ignore[arg-type]
