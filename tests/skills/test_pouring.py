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
from services.sim.liquid import Contents, VesselShape, pour_rate_ml_s
from services.skills.pouring import MU0_CP, UPRIGHT_RAD, PourConfig, PourController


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
    assert ctl.done and ctl.timed_out and 0.0 <= tilt <= UPRIGHT_RAD  # upright up to float noise


@pytest.mark.parametrize(("seed", "noise_g"), [(4, 0.020), (5, 0.004), (6, 0.020)])
def test_short_viscous_pour_with_3x_latency_stays_within_0_2_g(seed: int, noise_g: float) -> None:
    # 2 mL of 80 % glycerol with +100 ms latency: the flow is still rising when the target nears.
    # With the gains scaled by f (not f^(2/3)) these dev-split seeds overshot by +0.21 to +0.42 g.
    tr = run_pour(2.0, "glycerol_80", seed=seed, noise_g=noise_g, latency_s=0.15)
    assert not tr.timed_out and tr.spill_g == 0.0
    assert abs(tr.error_g) <= 0.2 and tr.overshoot_g <= 0.2, f"seed {seed}: error {tr.error_g:+.3f} g"


def test_gain_schedule_follows_the_viscosity_factor() -> None:
    base = PourConfig()
    hot = base.scheduled(60.0)
    expected = ((1 + math.sqrt(60.0 / MU0_CP)) / (1 + math.sqrt(1.0 / MU0_CP))) ** (2 / 3)
    assert hot.kp == pytest.approx(base.kp * expected) and hot.kd == pytest.approx(base.kd * expected)
    assert hot.max_rate_rad_s == base.max_rate_rad_s  # the rate limit is never scheduled up
    with pytest.raises(ValueError, match="target_g must be > 0"):
        PourController(0.0, lambda p: 1.0, base)


def _tilt_for_flow(shape: VesselShape, contents: Contents, flow_ml_s: float) -> float:
    """The tilt (rad) at which ``contents`` pour ``flow_ml_s`` from ``shape`` (bisection)."""
    lo, hi = 0.0, math.radians(110)
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if pour_rate_ml_s(shape, contents, mid) < flow_ml_s else (lo, mid)
    return (lo + hi) / 2


@pytest.mark.parametrize("flow_ml_s", [0.3, 1.0])
def test_gain_schedule_matches_the_sim_weir_flow_gain(flow_ml_s: float) -> None:
    # The loop gain is kp * dQ/dtilt. At the same flow the sim's weir law gives 80 % glycerol a
    # dQ/dtilt smaller than water's by about f^(-2/3), so the f^(2/3) schedule matches the loop
    # gains (within 5 % at 0.3 mL/s, 10 % at 1 mL/s: the tilted surface's 1/cos term bends it),
    # where scaling by f gave the viscous loop 1.3-1.4x water's gain.
    beaker = load_labware().kinds["beaker"]
    shape = VesselShape.of_kind(beaker)
    loop, old_loop = {}, {}
    for name in ("water", "glycerol_80"):
        contents = Contents(parts_ml={name: 60.0})
        tilt, h = _tilt_for_flow(shape, contents, flow_ml_s), 1e-5
        slope = (pour_rate_ml_s(shape, contents, tilt + h) - pour_rate_ml_s(shape, contents, tilt - h)) / (2 * h)
        loop[name] = slope * PourConfig().scheduled(contents.viscosity_cp).kp
        old_loop[name] = slope * (1 + math.sqrt(contents.viscosity_cp / MU0_CP))
    assert loop["glycerol_80"] == pytest.approx(loop["water"], rel=0.12)
    assert old_loop["glycerol_80"] / old_loop["water"] > 1.25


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
