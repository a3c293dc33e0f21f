"""Device skills on sim time: wait for the setpoint, then count; bounded time-outs; named failures."""

from __future__ import annotations

import pytest

from bench.pour_plant import PourPlant
from services.skills.devices import DeviceConfig, dispense, heat, stir
from services.skills.ports import SkillError
from tests.skills.fakes import FakeLab


def lab() -> FakeLab:
    return FakeLab(PourPlant("water", seed=1))


def test_stir_waits_for_speed_then_counts_the_time() -> None:
    f = lab()
    mean = stir(f, f, "flask_B", 300.0, 10.0)
    assert mean == pytest.approx(300.0, abs=DeviceConfig().rpm_tol)
    assert f.now_s() >= 10.0 + 4.0  # 1.5 s spin-up constant: ~4 s to come within 15 rpm, then 10 s
    assert f.calls == ["hotplate None 300", "hotplate None 0"]


def test_stir_without_the_bar_or_the_vessel_is_refused_by_name() -> None:
    f = lab()
    f.bar_inside = False
    with pytest.raises(SkillError, match="cannot stir flask_B: the stir bar is not in it"):
        stir(f, f, "flask_B", 300.0, 5.0)
    f = lab()
    f.on_plate = "beaker_A"
    with pytest.raises(SkillError, match="cannot stir flask_B: beaker_A is on the plate"):
        stir(f, f, "flask_B", 300.0, 5.0)
    assert f.calls[-1] == "hotplate None 0"


def test_a_stirrer_that_never_spins_up_times_out() -> None:
    f = lab()
    f.hotplate = lambda t, r: None  # type: ignore[method-assign]  # the setpoint never arrives
    with pytest.raises(SkillError, match="did not reach 300 rpm within 2 s"):
        stir(f, f, "flask_B", 300.0, 5.0, DeviceConfig(spinup_timeout_s=2.0))
    assert f.now_s() == pytest.approx(2.0, abs=0.2)


def test_heat_reaches_the_band_and_holds_it() -> None:
    f = lab()
    mean = heat(f, f, f, "flask_B", 40.0, 20.0, DeviceConfig(temp_tol_c=1.0))
    assert abs(mean - 40.0) <= 2.0 and f.calls[-1] == "hotplate None 0"
    f = lab()
    with pytest.raises(SkillError, match="did not reach 90 °C"):
        heat(f, f, f, "flask_B", 90.0, 5.0, DeviceConfig(heat_rate_c_s=5.0, heat_margin_s=5.0))


def test_dispense_stops_the_pump_at_the_mass() -> None:
    f = lab()
    added = dispense(f, f, f, "flask_B", "water", 5.0)
    assert added == pytest.approx(5.0 * 0.997, abs=0.15) and "stop_dispense" in f.calls
    assert f.pumped_g == pytest.approx(5.0 * 0.997, abs=0.15)  # what the pump delivered, not only what it read
