"""Calibration file formats, the MuJoCo camera conversion, and the benchmark command."""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import msgspec
import numpy as np
import pytest

from services.perception.calibration import (
    from_mujoco_camera,
    intrinsics_from_fovy,
    layout_calibration,
    load_calibration,
    save_calibration,
)
from services.perception.geometry import axis_angle_R

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_intrinsics_from_fovy_by_hand() -> None:
    k = intrinsics_from_fovy(90.0, 640, 480)
    assert k.fy == pytest.approx(240.0) and k.fx == pytest.approx(240.0)
    assert (k.cx, k.cy) == (319.5, 239.5)


def test_mujoco_camera_axes_are_converted_to_opencv() -> None:
    # A MuJoCo camera at (1, 0, 0.5) looking along world -x (its -z), its +y up = world +z.
    R_mj = np.stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], axis=1)  # columns x, y, z
    c = from_mujoco_camera(55.0, 640, 480, np.array([1.0, 0.0, 0.5]), R_mj.reshape(9))
    R = c.T()[:3, :3]
    assert R[:, 2] == pytest.approx([-1, 0, 0])  # optical axis forward = world -x
    assert R[:, 1] == pytest.approx([0, 0, -1])  # image down = world -z
    assert R[:, 0] == pytest.approx([0, 1, 0])  # image right = world +y


def test_round_trip_and_the_sims_matrix_format(tmp_path: pathlib.Path) -> None:
    cal = layout_calibration()
    save_calibration(cal, tmp_path / "c.json")
    back = load_calibration(tmp_path / "c.json")
    for name in cal.cameras:
        assert np.allclose(back.camera(name).T(), cal.camera(name).T())
    T = np.eye(4)
    T[:3, :3] = axis_angle_R((0, 1, 0), math.radians(120))
    T[:3, 3] = (1.0, 0.45, 0.72)
    sim = {
        "doc": "x",
        "cameras": [
            {
                "name": "cam1",
                "width_px": 1280,
                "height_px": 960,
                "K": [[922.0, 0, 639.5], [0, 922.0, 479.5], [0, 0, 1]],
                "dist": [0.0] * 5,
                "T_base_cam": T.tolist(),
                "rate_hz": 5.0,
            }
        ],
    }
    (tmp_path / "sim.json").write_text(json.dumps(sim))
    c = load_calibration(tmp_path / "sim.json").camera("cam1")
    assert np.allclose(c.T(), T) and c.intrinsics.fx == 922.0 and c.intrinsics.dist_coeffs == ()
    with pytest.raises(ValueError, match="cam1"):
        load_calibration(tmp_path / "c.json").camera("cam9")
    (tmp_path / "bad.json").write_text('{"cameras": {"cam1": {"intrinsics": {"fx": "a"}}}}')
    with pytest.raises(msgspec.ValidationError):
        load_calibration(tmp_path / "bad.json")


@pytest.mark.parametrize(("source", "objects"), [("sim", 40), ("synthetic", 12)])
def test_bench_command_writes_the_summary(tmp_path: pathlib.Path, source: str, objects: int) -> None:
    out = tmp_path / "b.json"
    r = subprocess.run(
        [sys.executable, "bench/perception.py", "--source", source, "--seeds", "0-1", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(out.read_text())["summary"]
    for mode in ("fused", "cam1", "cam2"):
        assert {"pos_mm_median", "pos_mm_p95", "rot_deg_median"} <= set(s[mode])
        assert s[mode]["localized"] + s[mode]["failures"] == s["objects"] == objects
    assert s["source"] == source and s["fused"]["pos_mm_median"] < 3.0
    # the sim guarantees every tag is seen by one camera at least; one camera alone misses some
    if source == "sim":
        assert s["fused"]["localized"] > max(s["cam1"]["localized"], s["cam2"]["localized"])
    assert "| fused |" in r.stdout
    # the headline is each mode's own localized set; the comparison flags agree with the numbers
    assert s["headline"].startswith("own:") and s["common_objects"] > 0
    for which, rows in (("own", s), ("common", s["common"])):
        for col, beats in s["fused_beats"][which].items():
            assert beats == (rows["fused"][col] < min(rows["cam1"][col], rows["cam2"][col])), (which, col)
