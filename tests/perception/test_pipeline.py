"""The perception core on synthetic two-camera frames with known ground truth.

Frames come from services.perception.synthetic (not the sim's renders yet), rendered from the
camera mounts and resolution of models/lab_layout.json.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from models import load_labware, load_layout
from schemas.perception import WorldStateRequest
from services.perception.calibration import layout_calibration
from services.perception.detect import TagDetector, solve_tag_pose
from services.perception.geometry import axis_angle_R, inv_T, make_T, pose_to_T
from services.perception.pipeline import PerceptionCore
from services.perception.synthetic import object_pose_on_table, render_view, support_height_m
from services.perception.tags import TagRegistry
from services.perception.world_state import pose_error

torch.set_num_threads(1)

LW, LAYOUT, CAL = load_labware(), load_layout(), layout_calibration()
# (object, cell, yaw deg, dx, dy): one of every kind, on the table and on both pieces of equipment.
SCENE = [
    ("beaker_A", "G2", 5.0, 0.01, -0.01),
    ("flask_B", "G7", -10.0, 0.0, 0.01),
    ("bottle_C", "G10", 12.0, -0.01, 0.0),
    ("box_A", "G12", 0.0, 0.0, 0.0),
    ("tube_A", "G5", -4.0, 0.0, 0.0),
    ("tube_B", "G8", 8.0, 0.0, 0.0),
    ("beaker_D", "G4", -15.0, 0.0, 0.0),
]


def scene() -> tuple[dict[str, np.ndarray], dict[str, str]]:
    poses, cells = {}, {}
    for obj, cell, yaw, dx, dy in SCENE:
        cx, cy = LAYOUT.grid.centre(cell)
        kind = LW.kinds[LW.kind_of(obj)]
        poses[obj] = object_pose_on_table(
            kind, cx + dx, cy + dy, math.radians(yaw), support_height_m(LAYOUT, cell)
        )
        cells[obj] = cell
    return poses, cells


def frames(poses: dict[str, np.ndarray], seed: int, hide: dict[str, tuple[str, ...]] | None = None) -> dict:
    rng = np.random.default_rng(seed)
    hide = hide or {}
    return {
        c: render_view(CAL.camera(c), poses, LW, rng, hide_tags=hide.get(c, ())) for c in ("cam1", "cam2")
    }


@pytest.fixture(scope="module")
def default_scene() -> tuple[dict[str, np.ndarray], dict[str, str], dict]:
    poses, cells = scene()
    return poses, cells, frames(poses, seed=0)


def test_single_tag_pnp_against_ground_truth(default_scene) -> None:
    poses, _, fr = default_scene
    reg = TagRegistry()
    cam = CAL.camera("cam1")
    obs = {o.tag_id: o for o in TagDetector().detect(fr["cam1"], cam.intrinsics, reg.sides_m(), "cam1")}
    T_true = inv_T(cam.T()) @ poses["beaker_A"] @ reg.T_obj_tag("beaker_A")
    o = obs[LW.instances["beaker_A"]]
    # Raw single-view PnP: the direction to the tag is precise, its depth much less so.
    ray_err = math.degrees(
        math.acos(
            o.T_cam_tag[:3, 3]
            @ T_true[:3, 3]
            / np.linalg.norm(o.T_cam_tag[:3, 3])
            / np.linalg.norm(T_true[:3, 3])
        )
    )
    assert ray_err < 0.05
    assert abs(o.distance_m - np.linalg.norm(T_true[:3, 3])) < 0.03
    assert o.reproj_px < 0.5


def test_fused_world_state_of_the_default_scene(default_scene) -> None:
    poses, cells, fr = default_scene
    core = PerceptionCore(CAL)
    core.observe(fr, stamp_ns=1_000)
    ws = core.ground(WorldStateRequest(targets=("beaker_A",), mounted_tool="two_finger"), stamp_ns=1_000)
    assert ws.ok, ws.errors
    got = {o.id: o for o in ws.objects}
    assert set(got) == set(poses)
    for obj, T_true in poses.items():
        pos_mm, rot_deg = pose_error(pose_to_T(got[obj].pose), T_true)
        assert pos_mm <= 3.0, (obj, pos_mm)
        assert rot_deg <= 1.0, (obj, rot_deg)
        assert got[obj].source == "fused", obj
        assert got[obj].cell == cells[obj]
        assert ws.grid[cells[obj]] == obj
    assert sum(v is not None for v in ws.grid.values()) == len(poses)
    assert got["beaker_A"].inflate_m == 0.0 and got["beaker_A"].is_target
    assert got["flask_B"].inflate_m == pytest.approx(0.01) and not got["flask_B"].is_target
    assert ws.mounted_tool == "two_finger"
    assert {e.id: e.cell for e in ws.equipment} == {"scale": "G5", "stirrer": "G8"}


def test_one_camera_occluded_uses_the_other_view(default_scene) -> None:
    poses, _, _ = default_scene
    fr = frames(poses, seed=1, hide={"cam2": ("flask_B",), "cam1": ("bottle_C",)})
    core = PerceptionCore(CAL)
    core.observe(fr, stamp_ns=5)
    ws = core.ground(WorldStateRequest(), stamp_ns=5)
    got = {o.id: o for o in ws.objects}
    for obj, cam in (("flask_B", "cam1"), ("bottle_C", "cam2")):
        assert got[obj].source == "single" and got[obj].cameras == (cam,)
        pos_mm, rot_deg = pose_error(pose_to_T(got[obj].pose), poses[obj])
        assert pos_mm <= 5.0, (obj, pos_mm)
        assert rot_deg <= 2.0, (obj, rot_deg)


def test_both_cameras_occluded_names_the_object_and_gives_no_stale_pose(default_scene) -> None:
    poses, _, fr = default_scene
    core = PerceptionCore(CAL)
    core.observe(fr, stamp_ns=1_000_000_000)
    seen = core.tracker.last("tube_A")
    assert seen is not None
    hidden = frames(poses, seed=2, hide={"cam1": ("tube_A",), "cam2": ("tube_A",)})
    t2 = 3_000_000_000
    core.observe(hidden, stamp_ns=t2)
    # Between boundaries the last validated pose stays in effect ...
    last = core.tracker.last("tube_A")
    assert last is not None and last.seen_ns == 1_000_000_000
    assert np.array_equal(last.T_base_obj, seen.T_base_obj)
    # ... but at a boundary an unseen object is an error, not a stale pose.
    ws = core.ground(WorldStateRequest(targets=("tube_A",)), stamp_ns=t2)
    assert not ws.ok
    assert [e.object_id for e in ws.errors] == ["tube_A"]
    assert ws.errors[0].code == "unavailable" and "tube_A" in ws.errors[0].message
    assert "tube_A" not in {o.id for o in ws.objects}
    assert ws.grid["G5"] is None
    assert len(ws.objects) == len(poses) - 1


def test_required_object_never_seen_and_unknown_ids() -> None:
    core = PerceptionCore(CAL)
    ws = core.ground(WorldStateRequest(required=("flask_D", "beaker_Z"), mounted_tool="gripper9"), stamp_ns=0)
    by = {e.object_id or e.field: e for e in ws.errors}
    assert by["flask_D"].code == "unavailable" and "never seen" in by["flask_D"].message
    assert by["beaker_Z"].code == "unknown_object"
    assert by["mounted_tool"].code == "invalid_request"


def test_nan_from_ippe_square_falls_back_to_a_finite_pose() -> None:
    # Integer corners exactly symmetric about the principal point column (DEPENDENCIES.md 6).
    K = np.array([[500.0, 0, 320.0], [0, 500.0, 240.0], [0, 0, 1]])
    corners = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])
    cands = solve_tag_pose(corners, 0.04, K, np.zeros(0))
    assert cands, "no finite pose"
    T = cands[0].T_cam_tag
    assert np.isfinite(T).all()
    assert T[2, 3] == pytest.approx(0.5, rel=1e-3)  # 40 px for 40 mm at f = 500 -> 0.5 m
    assert T[0, 3] == pytest.approx(0.0, abs=1e-9)


def test_wrong_image_size_is_refused() -> None:
    cam = CAL.camera("cam1")
    with pytest.raises(ValueError, match="calibration says"):
        TagDetector().detect(np.zeros((10, 10), np.uint8), cam.intrinsics, {0: 0.04}, "cam1")


def test_upright_prior_snaps_small_tilt_only() -> None:
    from services.perception.world_state import object_from_tag

    reg = TagRegistry()
    T_obj_tag = reg.T_obj_tag("beaker_B")
    T_true = make_T(axis_angle_R((0, 0, 1), 0.3), (0.4, 0.1, 0.0425))
    tilted = T_true @ T_obj_tag @ make_T(axis_angle_R((1, 0, 0), math.radians(2)), (0, 0, 0))
    snapped = object_from_tag(tilted, T_obj_tag, upright_snap_deg=10.0)
    assert pose_error(snapped, T_true) == pytest.approx((0.0, 0.0), abs=1e-6)
    fallen = T_true @ make_T(axis_angle_R((1, 0, 0), math.radians(30)), (0, 0, 0))
    kept = object_from_tag(fallen @ T_obj_tag, T_obj_tag, upright_snap_deg=10.0)
    assert pose_error(kept, fallen) == pytest.approx((0.0, 0.0), abs=1e-6)
