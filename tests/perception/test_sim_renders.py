"""The perception core on MuJoCo renders of the sim's lab, against the sim's ground truth.

Production code never imports ``services.sim``; only these tests do, for frames and truth. The
calibration is the file the sim wrote (``models/camera_calibration.json``), as on a real rig.
Default scene (``Lab.reset(None)``): 20 tagged objects, 7 on the grid, 13 on the side strips.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from schemas.perception import WorldState, WorldStateRequest
from services.perception.calibration import load_calibration
from services.perception.geometry import pose_to_T
from services.perception.pipeline import PerceptionCore
from services.perception.tags import TagRegistry
from services.perception.world_state import pose_error

torch.set_num_threads(1)

ROOT = pathlib.Path(__file__).resolve().parents[2]
CAL = load_calibration(ROOT / "models" / "camera_calibration.json")
REG = TagRegistry()
ALL = tuple(sorted(REG.by_object))
TWO_VIEW_POS_MM, TWO_VIEW_ROT_DEG, ONE_VIEW_POS_MM = 3.0, 1.0, 5.0


@dataclass(frozen=True)
class SimScene:
    frames: dict[str, np.ndarray]
    T_obj: dict[str, np.ndarray]
    T_tag: dict[str, np.ndarray]
    cells: dict[str, str | None]


@pytest.fixture(scope="module")
def default_scene() -> SimScene:
    from services.sim import cameras as simcam
    from services.sim.lab import Lab

    lab = Lab()
    try:
        reply = lab.reset(None)
        frames = {c: lab.render(c) for c in ("cam1", "cam2")}
        T_obj = {o.object_id: pose_to_T(o.T_base_obj) for o in lab.poses(ALL).objects}
        T_tag = {o: simcam.body_pose(lab.m, lab.d, o) @ simcam.tag_pose_in_object(o) for o in ALL}
        return SimScene(frames, T_obj, T_tag, {o: reply.cells.get(o) for o in ALL})
    finally:
        lab.close()


def ground(scene: SimScene, cams: tuple[str, ...]) -> tuple[PerceptionCore, WorldState]:
    core = PerceptionCore(CAL)
    core.observe({c: scene.frames[c] for c in cams}, stamp_ns=10, color="rgb")
    return core, core.ground(WorldStateRequest(required=ALL), stamp_ns=10)


def errors(ws: WorldState, scene: SimScene) -> dict[str, tuple[float, float, float, float]]:
    """{object: (object pos mm, object rot deg, implied tag pos mm, implied tag rot deg)}."""
    out = {}
    for o in ws.objects:
        T = pose_to_T(o.pose)
        pe, re = pose_error(T, scene.T_obj[o.id])
        te, tr = pose_error(T @ REG.T_obj_tag(o.id), scene.T_tag[o.id])
        out[o.id] = (pe, re, te, tr)
    return out


def test_the_sims_tag_mounting_is_the_registrys(default_scene: SimScene) -> None:
    # Eq. 3's offset must be the one the sim built, or every pose carries a fixed error.
    for o in ALL:
        T_obj_tag = np.linalg.inv(default_scene.T_obj[o]) @ default_scene.T_tag[o]
        assert np.allclose(T_obj_tag, REG.T_obj_tag(o), atol=1e-9), o


def test_detections_per_camera_cover_every_tag(default_scene: SimScene) -> None:
    core, ws = ground(default_scene, ("cam1", "cam2"))
    seen = {c: {o.tag_id for o in obs} for c, obs in core.last_observations.items()}
    both = seen["cam1"] & seen["cam2"]
    print(f"\ndetected: cam1 {len(seen['cam1'])}, cam2 {len(seen['cam2'])}, both {len(both)} of {len(ALL)}")
    assert seen["cam1"] | seen["cam2"] == set(REG.by_id)
    assert len(both) >= 10
    assert ws.ok and len(ws.objects) == len(ALL)
    assert {o.id for o in ws.objects if o.source == "fused"} == {REG.by_id[t].object_id for t in both}


def test_default_scene_pose_errors(default_scene: SimScene) -> None:
    _, ws = ground(default_scene, ("cam1", "cam2"))
    errs = errors(ws, default_scene)
    src = {o.id: o.source for o in ws.objects}
    worst = {s: max((e for o, e in errs.items() if src[o] == s), key=lambda e: e[0]) for s in ("fused", "single")}
    print(f"\nworst (obj mm, obj deg, tag mm, tag deg): {worst}")
    for obj, (pe, re, te, tr) in errs.items():
        if src[obj] == "fused":
            assert pe <= TWO_VIEW_POS_MM and re <= TWO_VIEW_ROT_DEG, (obj, pe, re)
            assert te <= TWO_VIEW_POS_MM and tr <= TWO_VIEW_ROT_DEG, (obj, te, tr)
        else:
            assert pe <= ONE_VIEW_POS_MM and te <= ONE_VIEW_POS_MM, (obj, pe, te)


@pytest.mark.parametrize("kept", ["cam1", "cam2"])
def test_one_camera_occluded(default_scene: SimScene, kept: str) -> None:
    core, ws = ground(default_scene, (kept,))
    seen = {REG.by_id[o.tag_id].object_id for o in core.last_observations[kept]}
    assert {o.id for o in ws.objects} == seen and len(seen) >= 10
    for obj, (pe, _, te, _) in errors(ws, default_scene).items():
        assert pe <= ONE_VIEW_POS_MM and te <= ONE_VIEW_POS_MM, (obj, pe, te)
    # every object the kept camera does not see is named, none is reported with a pose
    named = {e.object_id for e in ws.errors}
    assert named == set(ALL) - seen
    assert all(e.code == "unavailable" and f"object {e.object_id} " in e.message for e in ws.errors)


def test_both_cameras_occluded_names_every_object(default_scene: SimScene) -> None:
    core, _ = ground(default_scene, ("cam1", "cam2"))
    # 2 s later both views are blocked: a required object's pose from 10 ns is stale and never reported;
    # the others keep their last validated pose, marked as tracked.
    later = 2_000_000_010
    core.observe({}, stamp_ns=later)
    ws = core.ground(WorldStateRequest(targets=("beaker_A",), required=tuple(ALL)), stamp_ns=later)
    assert ws.objects == () and not ws.ok
    assert sorted(str(e.object_id) for e in ws.errors) == list(ALL)
    e = next(e for e in ws.errors if e.object_id == "beaker_A")
    assert e.code == "unavailable" and "beaker_A" in e.message and "2.00 s before" in e.message
    ws = core.ground(WorldStateRequest(targets=("beaker_A",)), stamp_ns=later)
    assert [e.object_id for e in ws.errors] == ["beaker_A"]
    assert {o.id for o in ws.objects} == set(ALL) - {"beaker_A"} and {o.source for o in ws.objects} == {"tracked"}


def test_grid_cells(default_scene: SimScene) -> None:
    _, ws = ground(default_scene, ("cam1", "cam2"))
    got = {o.id: o.cell for o in ws.objects}
    assert got == default_scene.cells
    on_grid = {c: o for o, c in default_scene.cells.items() if c is not None}
    assert len(on_grid) == 7
    assert {c: o for c, o in ws.grid.items() if o is not None} == on_grid
    assert sum(o is None for o in ws.grid.values()) == 12 - len(on_grid)
