"""The support-plane prior: an upright object's tag is put at the height of what the object stands
on, decided by where the object's centre is, not its tag."""

from __future__ import annotations

import numpy as np

from models import load_layout
from services.perception.world_state import ObjectTracker, table_top_z_m

LAYOUT = load_layout()
CAM = np.array([1.3, 0.25, 0.9])  # a camera in front of the grid, looking back at it


def _tag_on(tracker: ObjectTracker, obj: str, x: float, y: float, support_z: float) -> np.ndarray:
    """T_base_tag of ``obj`` standing upright at (x, y) on a surface at ``support_z``, yaw 0."""
    kind = tracker.registry.kind(obj)
    T_obj = np.eye(4)
    T_obj[:3, 3] = (x, y, support_z + kind.full_height_m / 2)
    return T_obj @ tracker.registry.T_obj_tag(obj)


def _placed(tracker: ObjectTracker, obj: str, T_true: np.ndarray, depth_error_m: float,
            cam: np.ndarray = CAM) -> np.ndarray:
    """What the prior makes of a view from ``cam`` whose depth along the ray is off by ``depth_error_m``."""
    ray = (T_true[:3, 3] - cam) / np.linalg.norm(T_true[:3, 3] - cam)
    seen = T_true.copy()
    seen[:3, 3] = T_true[:3, 3] + depth_error_m * ray
    return tracker._on_support_plane(obj, seen, ((cam, seen[:3, 3]),), (1.0,))


def test_an_object_beside_the_scale_whose_tag_lies_over_its_cell_stays_on_the_table() -> None:
    tracker = ObjectTracker()
    table = table_top_z_m(LAYOUT)
    sx, sy = LAYOUT.grid.centre(LAYOUT.equipment["scale"].cell)
    half = LAYOUT.grid.cell_size_m[0] / 2
    # the centre 12 mm inside the neighbouring cell, toward the cameras' side the tag sits beyond it
    x = sx - half - 0.012 if sx > LAYOUT.grid.centre("G1")[0] else sx + half + 0.012
    T = _tag_on(tracker, "bottle_A", x, sy, table)
    assert LAYOUT.grid.cell_at(float(T[0, 3]), float(T[1, 3])) == LAYOUT.equipment["scale"].cell  # the trap
    out = _placed(tracker, "bottle_A", T, 0.02)
    assert np.abs(out[:3, 3] - T[:3, 3]).max() < 1e-6  # on the table, where it is


def test_an_object_on_the_scale_is_put_at_the_scale_top() -> None:
    tracker = ObjectTracker()
    eq = LAYOUT.equipment["scale"]
    sx, sy = LAYOUT.grid.centre(eq.cell)
    T = _tag_on(tracker, "flask_B", sx, sy, table_top_z_m(LAYOUT) + eq.size_m[2])
    out = _placed(tracker, "flask_B", T, -0.03)
    assert np.abs(out[:3, 3] - T[:3, 3]).max() < 1e-6


def test_an_object_on_the_stirrer_is_put_at_its_top_whatever_the_depth_error() -> None:
    tracker = ObjectTracker()
    eq = LAYOUT.equipment["stirrer"]
    sx, sy = LAYOUT.grid.centre(eq.cell)
    room = eq.size_m[0] / 2 - tracker.registry.kind("flask_B").radius_m
    for dx, dy in ((0.0, 0.0), (room, 0.0), (room, -room), (-room, room), (room, room)):
        T = _tag_on(tracker, "flask_B", sx + dx, sy + dy, table_top_z_m(LAYOUT) + eq.size_m[2])
        for cam in (CAM, np.array([1.0, -0.5, 0.72]), np.array([1.0, 0.5, 0.72])):  # and the lab's two mounts
            for err in (-0.03, -0.01, 0.0, 0.01, 0.03):
                out = _placed(tracker, "flask_B", T, err, cam)
                assert np.abs(out[:3, 3] - T[:3, 3]).max() < 1e-6, (dx, dy, cam, err)


def test_an_object_on_the_table_in_front_of_the_stirrer_stays_on_the_table() -> None:
    tracker = ObjectTracker()
    sx, sy = LAYOUT.grid.centre(LAYOUT.equipment["stirrer"].cell)
    half = LAYOUT.equipment["stirrer"].size_m[0] / 2
    T = _tag_on(tracker, "beaker_A", sx + half + 0.045, sy, table_top_z_m(LAYOUT))  # beside it, camera side
    for err in (-0.02, 0.0, 0.02):
        out = _placed(tracker, "beaker_A", T, err)
        assert np.abs(out[:3, 3] - T[:3, 3]).max() < 1e-6, err
