"""Adaptive pouring: the controller's phases, limits and accuracy on the sim's liquid and scale."""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import pytest

from bench.pour_plant import run_pour
from models import load_labware
from models.vessels import interior_radius_m, onset_tilt_rad, retained_volume_ml
from services.skills.pouring import MU0_CP, PourConfig, PourController


@pytest.mark.parametrize(("reagent", "ml"), [("water", 1.0), ("water", 20.0), ("glycerol_80", 1.0),
                                             ("glycerol_50", 10.0), ("glycerol_80", 20.0)])
def test_pours_within_0_2_g_without_spilling(reagent: str, ml: float) -> None:
    tr = run_pour(ml, reagent, seed=7)
    assert not tr.timed_out
    assert abs(tr.error_g) <= 0.2, f"{reagent} {ml} mL: error {tr.error_g:+.3f} g"
    assert tr.spill_g == 0.0
    assert tr.phases[:3] == ("approach", "regulate", "return") and tr.phases[-1] == "done"
    assert tr.max_rate_rad_s <= PourConfig().max_rate_rad_s + 1e-12  # the tilt-rate limit holds
    assert tr.max_tilt_deg < math.degrees(PourConfig().max_tilt_rad)


def test_a_vessel_that_cannot_pour_times_out_and_returns_upright() -> None:
    cfg = PourConfig(timeout_s=5.0)
    ctl = PourController(5.0, lambda poured: math.radians(150), cfg)  # onset beyond the tilt limit
    tilt, t = 0.0, 0.0
    while not ctl.done and t < 60:
        rate = ctl.update(t, 100.0, tilt).tilt_rate_rad_s
        tilt = max(0.0, tilt + rate / cfg.rate_hz)
        t += 1 / cfg.rate_hz
        assert tilt <= cfg.max_tilt_rad + cfg.max_rate_rad_s / cfg.rate_hz
    assert ctl.done and ctl.timed_out and tilt == 0.0


def test_gain_schedule_follows_the_viscosity_factor() -> None:
    base = PourConfig()
    hot = base.scheduled(60.0)
    expected = (1 + math.sqrt(60.0 / MU0_CP)) / (1 + math.sqrt(1.0 / MU0_CP))
    assert hot.kp == pytest.approx(base.kp * expected) and hot.kd == pytest.approx(base.kd * expected)
    assert hot.max_rate_rad_s == base.max_rate_rad_s  # the rate limit is never scheduled up
    with pytest.raises(ValueError, match="target_g must be > 0"):
        PourController(0.0, lambda p: 1.0, base)


def test_vessel_geometry_matches_its_closed_form() -> None:
    beaker = load_labware().kinds["beaker"]
    r, h = interior_radius_m(beaker), beaker.height_m
    assert math.pi * r * r * h * 1e6 == pytest.approx(beaker.capacity_ml)
    for tilt in (0.05, 0.2, 0.5):  # the surface stays above the whole base: pi r^2 (h - r tan)
        assert retained_volume_ml(r, h, tilt) == pytest.approx(math.pi * r * r * (h - r * math.tan(tilt)) * 1e6,
                                                               rel=1e-9)
    onset = onset_tilt_rad(r, h, 60.0)
    assert retained_volume_ml(r, h, onset) == pytest.approx(60.0, abs=0.01)
    assert retained_volume_ml(r, h, math.pi / 2) == 0.0


def test_benchmark_writes_its_summary(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "pour.json"
    root = pathlib.Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, str(root / "bench" / "pouring.py"), "--seeds", "1-1", "--targets", "2",
                        "--reagents", "water", "--settings", "nominal", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    summary = json.loads(out.read_text())["summary"]
    assert summary["n"] == 1 and summary["abs_err_g_max"] <= 0.2 and summary["spill_g_max"] == 0.0
    assert "| nominal | water | 1 |" in r.stdout
