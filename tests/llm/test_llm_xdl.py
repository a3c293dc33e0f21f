"""Units, XDL parsing (the syntax layer) and canonical rendering."""

from __future__ import annotations

import msgspec
import pytest

from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer, XdlProtocol
from services.llm.units import format_number, format_quantity, parse_quantity
from services.llm.xdl import parse, render


@pytest.mark.parametrize(
    ("text", "kind", "value"),
    [
        ("10 ml", "volume", 10.0),
        ("10mL", "volume", 10.0),
        ("2.5 millilitres", "volume", 2.5),
        ("0.012 L", "volume", 12.0),
        ("500 uL", "volume", 0.5),
        ("0.5 min", "time", 30.0),
        ("30 sec", "time", 30.0),
        ("2 h", "time", 7200.0),
        ("45", "time", 45.0),
        ("300 rpm", "speed", 300.0),
        ("300 RPM", "speed", 300.0),
        ("60 °C", "temp", 60.0),
        ("60 C", "temp", 60.0),
        ("60degC", "temp", 60.0),
        ("333.15 K", "temp", 60.0),
        ("212 °F", "temp", 100.0),
        ("-5 °C", "temp", -5.0),
    ],
)
def test_parse_quantity_variants(text: str, kind: str, value: float) -> None:
    assert parse_quantity(text, kind) == pytest.approx(value)  # type: ignore[arg-type]


def test_parse_quantity_errors_name_the_text() -> None:
    with pytest.raises(ValueError, match=r"cannot parse volume '10 gallons': unknown unit 'gallons'"):
        parse_quantity("10 gallons", "volume")
    with pytest.raises(ValueError, match=r"cannot parse time 'soon'"):
        parse_quantity("soon", "time")
    # a time unit is not a volume unit
    with pytest.raises(ValueError, match="unknown unit 's'"):
        parse_quantity("10 s", "volume")


def test_format_canonical() -> None:
    assert format_number(10.0) == "10"
    assert format_number(12.50) == "12.5"
    assert format_number(-0.0) == "0"
    assert format_quantity(30.0, "time") == "30 s"
    assert format_quantity(60.0, "temp") == "60 °C"
    assert format_quantity(300.0, "speed") == "300 RPM"


STEPS: list[Step] = [
    Add(vessel="beaker_A", reagent="water", volume_ml=12.5),
    Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=10.0),
    Stir(vessel="flask_B", time_s=20.0, stir_speed_rpm=300.0),
    HeatChill(vessel="flask_B", temp_c=60.0, time_s=300.0),
    CleanVessel(vessel="beaker_A", solvent="ethanol"),
    Move(object="box_A", place="G4"),
]


def test_render_is_canonical_and_round_trips() -> None:
    text = render(STEPS)
    assert render(STEPS) == text
    assert '<Add vessel="beaker_A" reagent="water" volume="12.5 mL"/>' in text
    assert '<HeatChill vessel="flask_B" temp="60 °C" time="300 s"/>' in text
    assert '<Move object="box_A" place="G4"/>' in text
    assert '<Component id="flask_B" type="flask"/>' in text
    assert '<Reagent name="ethanol"/>' in text
    steps, issues = parse(text)
    assert issues == []
    assert steps == STEPS


def test_parse_accepts_unit_variants_and_default_speed() -> None:
    text = (
        '<XDL><Synthesis><Procedure><Stir vessel="beaker_A" time="0.5 min"/>'
        '<HeatChill vessel="beaker_A" temp="60 C" time="5 min"/>'
        '<Add vessel="beaker_A" reagent="water" volume="10mL"/></Procedure></Synthesis></XDL>'
    )
    steps, issues = parse(text)
    assert issues == []
    assert steps == [
        Stir(vessel="beaker_A", time_s=30.0, stir_speed_rpm=250.0),
        HeatChill(vessel="beaker_A", temp_c=60.0, time_s=300.0),
        Add(vessel="beaker_A", reagent="water", volume_ml=10.0),
    ]


def test_protocol_json_intermediate_form_round_trips() -> None:
    p = XdlProtocol(xdl=render(STEPS), steps=tuple(STEPS))
    raw = msgspec.json.encode(p)
    assert b'"op":"Transfer"' in raw and b'"volume_ml":10.0' in raw
    assert msgspec.json.decode(raw, type=XdlProtocol) == p
    with pytest.raises(msgspec.ValidationError, match="unknown field `speed`"):
        msgspec.json.decode(b'{"op":"Stir","vessel":"a","time_s":1,"speed":3}', type=Step)
