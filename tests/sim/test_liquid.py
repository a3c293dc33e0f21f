"""Liquid model: closed-form retained volume, mass conservation, viscosity, transport spill,
the pump and the drain on the books, and the shared vessel and reagent data."""

import math

import pytest

from models import load_labware, load_reagents
from models import vessels as vessel_geometry
from services.sim.liquid import (
    Contents,
    LiquidState,
    VesselFrame,
    VesselShape,
    pour_rate_ml_s,
    reagent,
    retained_volume_ml,
)

BEAKER = VesselShape.of_kind(load_labware().kinds["beaker"])
FLASK = VesselShape.of_kind(load_labware().kinds["flask"])


def test_effective_radius_gives_capacity() -> None:
    assert BEAKER.capacity_ml == pytest.approx(200.0, rel=1e-12)
    assert FLASK.capacity_ml == pytest.approx(150.0, rel=1e-12)
    assert (BEAKER.height_m, BEAKER.lip_radius_m) == (0.085, 0.030)
    # The same radius as the pouring skill's (models/vessels.py): r = sqrt(V / (pi h)).
    assert BEAKER.radius_m == vessel_geometry.interior_radius_m(load_labware().kinds["beaker"])
    assert BEAKER.radius_m == pytest.approx(math.sqrt(200e-6 / (math.pi * 0.085)), rel=1e-15)


def test_reagents_come_from_models_reagents_json() -> None:
    for name, r in load_reagents().reagents.items():
        assert reagent(name) == r
    assert reagent("glycerol_80").viscosity_cp == 60.1 and reagent("ethanol").density_g_ml == 0.789
    assert Contents({"water": 10.0, "ethanol": 5.0}).mass_g == pytest.approx(10 * 0.997 + 5 * 0.789, rel=1e-15)
    with pytest.raises(ValueError, match="unknown reagent 'mercury'; reagents: water, ethanol"):
        reagent("mercury")


def test_pump_and_drain_keep_the_books_balanced() -> None:
    st = LiquidState({"a": Contents({"water": 50.0}), "b": Contents()}, {"a": BEAKER, "b": FLASK})
    b0 = st.balance_g
    st.supply("b", "ethanol", 12.0, 20.0)
    st.supply(None, "ethanol", 0.5, 20.0)  # no vessel under the nozzle: spilled, from the pump
    assert st.contents["b"].parts_ml == {"ethanol": 12.0}
    assert st.spilled_by["pump"] == 0.5
    assert st.total_mass_g == pytest.approx(50 * 0.997 + 12.5 * 0.789, rel=1e-12)
    assert st.drain("a") == {"water": 50.0}
    assert st.contents["a"].volume_ml == 0.0 and st.drained_ml == {"water": 50.0}
    assert st.spilled_ml == {"ethanol": 0.5}  # drained is not spilled
    assert st.balance_g == pytest.approx(b0, abs=1e-9)


@pytest.mark.parametrize("deg", [0.0, 5.0, 20.0, 40.0])
def test_retained_volume_closed_form_before_base_shows(deg: float) -> None:
    # While the surface still covers the base (h >= 2 r tan(theta)): V = pi r^2 (h - r tan(theta)).
    t = math.tan(math.radians(deg))
    r, h = BEAKER.radius_m, BEAKER.height_m
    assert h >= 2 * r * t
    expected = math.pi * r * r * (h - r * t) * 1e6
    assert retained_volume_ml(BEAKER, math.radians(deg)) == pytest.approx(expected, rel=1e-9)


def test_retained_volume_wedge_closed_form() -> None:
    # Plane through the low rim point and the far base edge (tan = h / 2r): the liquid is half the
    # cylinder of height h, pi r^2 h / 2.
    r, h = BEAKER.radius_m, BEAKER.height_m
    theta = math.atan(h / (2 * r))
    assert retained_volume_ml(BEAKER, theta) == pytest.approx(math.pi * r * r * h / 2 * 1e6, rel=1e-9)
    assert retained_volume_ml(BEAKER, theta + 1e-9) == pytest.approx(math.pi * r * r * h / 2 * 1e6, rel=1e-6)
    # Past it the retained volume keeps falling toward 0 at 90°.
    v = [retained_volume_ml(BEAKER, math.radians(a)) for a in (60, 70, 80, 89)]
    assert all(x > y for x, y in zip(v, v[1:], strict=False)) and v[-1] < 1.0
    assert retained_volume_ml(BEAKER, math.radians(90)) == 0.0


def test_flow_grows_with_tilt_and_falls_with_viscosity() -> None:
    rates = {}
    for name in ("water", "ethanol", "glycerol_50", "glycerol_80"):
        c = Contents({name: 150.0})
        rates[name] = [pour_rate_ml_s(BEAKER, c, math.radians(a)) for a in (42, 50, 60)]
    for r in rates.values():
        assert r[0] < r[1] < r[2]
    assert rates["water"][1] > rates["ethanol"][1] > rates["glycerol_50"][1] > rates["glycerol_80"][1] > 0
    # Below the tilt where the surface reaches the rim nothing flows: 150 ml in 200 ml, r tan(th) < h/4.
    assert pour_rate_ml_s(BEAKER, Contents({"water": 150.0}), math.radians(10)) == 0.0


def _frames(tilt_deg: float, lip: tuple[float, float, float], carried: bool = False) -> dict[str, VesselFrame]:
    return {
        "src": VesselFrame(math.radians(tilt_deg), lip, (0.0, 0.0, 0.2), carried),
        "dst": VesselFrame(0.0, (0.3, 0.0, 0.12), (0.3, 0.0, 0.12), False),
    }


def test_pour_into_target_conserves_mass_and_spills_nothing() -> None:
    st = LiquidState(
        {"src": Contents({"glycerol_50": 120.0}), "dst": Contents({"water": 10.0})}, {"src": BEAKER, "dst": FLASK}
    )
    m0 = st.total_mass_g
    for _ in range(3000):
        st.step(0.01, _frames(70.0, (0.305, 0.004, 0.16)))
    assert st.contents["dst"].volume_ml > 60.0
    assert abs(st.total_mass_g - m0) < 1e-6
    assert st.spilled_ml == {}
    assert st.contents["src"].volume_ml + st.contents["dst"].volume_ml == pytest.approx(130.0, abs=1e-9)


def test_pour_missing_the_opening_is_spilled_and_counted() -> None:
    st = LiquidState({"src": Contents({"water": 120.0}), "dst": Contents()}, {"src": BEAKER, "dst": FLASK})
    m0 = st.total_mass_g
    for _ in range(500):
        st.step(0.01, _frames(60.0, (0.3 + FLASK.lip_radius_m + 0.002, 0.0, 0.16)))
    assert st.contents["dst"].volume_ml == 0.0
    assert st.spilled_by["src"] == pytest.approx(120.0 - st.contents["src"].volume_ml, abs=1e-9)
    assert st.spilled_by["src"] > 10.0
    assert abs(st.total_mass_g - m0) < 1e-6


@pytest.mark.parametrize(("tilt_deg", "spills"), [(30.0, True), (4.9, False), (0.0, False)])
def test_carried_vessel_spills_only_past_five_degrees(tilt_deg: float, spills: bool) -> None:
    # 100 ml in a 200 ml beaker: at 30° the static surface is still below the rim (no weir flow),
    # so what leaves is transport slosh alone.
    st = LiquidState({"src": Contents({"water": 100.0}), "dst": Contents()}, {"src": BEAKER, "dst": FLASK})
    assert pour_rate_ml_s(BEAKER, st.contents["src"], math.radians(30)) == 0.0
    for _ in range(200):
        st.step(0.01, _frames(tilt_deg, (0.0, 0.0, 0.2), carried=True))
    spilled = st.spilled_by.get("src", 0.0)
    if spills:
        # Rate 0.5 /s/rad * (30° - 5°) * V: over 2 s, V = 100 exp(-0.5 * 0.4363 * 2).
        assert spilled == pytest.approx(100.0 * (1 - math.exp(-0.5 * math.radians(25) * 2)), rel=2e-3)
    else:
        assert spilled == 0.0
