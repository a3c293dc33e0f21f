"""The 3-layer validator: every error class with its exact message, and valid protocols that pass."""

from __future__ import annotations

import pytest

from schemas.llm import InventoryItem
from services.llm.validator import validate

INV = (
    InventoryItem(id="beaker_A", kind="beaker"),
    InventoryItem(id="beaker_B", kind="beaker", volume_ml=50.0, reagent="water"),
    InventoryItem(id="flask_A", kind="flask"),
    InventoryItem(id="tube_A", kind="tube", volume_ml=10.0, reagent="ethanol"),
    InventoryItem(id="bottle_A", kind="bottle", volume_ml=200.0, reagent="acetone"),
    InventoryItem(id="box_A", kind="box"),
)


def doc(*steps: str) -> str:
    return "<XDL><Synthesis><Hardware/><Reagents/><Procedure>" + "".join(steps) + "</Procedure></Synthesis></XDL>"


VALID = [
    doc('<Add vessel="beaker_A" reagent="water" volume="10 mL"/>', '<Stir vessel="beaker_A" time="30 s"/>'),
    doc('<Transfer from_vessel="beaker_B" to_vessel="flask_A" volume="50 mL"/>',
        '<HeatChill vessel="flask_A" temp="60 °C" time="5 min"/>', '<CleanVessel vessel="beaker_B"/>'),
    doc('<Move object="box_A" place="G4"/>', '<Move object="tube_A" place="stirrer"/>',
        '<Stir vessel="tube_A" time="0.5 min" stir_speed="1500 rpm"/>'),
    # fill exactly to capacity (tube 15 mL) is allowed; chill to the bottom of the range
    doc('<Add vessel="tube_A" reagent="ethanol" volume="5mL"/>', '<HeatChill vessel="tube_A" temp="-20 C" time="1 s"/>'),
    # empty by transfer, refill, then stir: the simulation tracks the volumes
    doc('<Transfer from_vessel="tube_A" to_vessel="beaker_A" volume="10 ml"/>',
        '<Add vessel="tube_A" reagent="water" volume="2 mL"/>', '<Stir vessel="tube_A" time="10 s"/>'),
]


@pytest.mark.parametrize("text", VALID)
def test_valid_protocols_pass(text: str) -> None:
    r = validate(text, INV)
    assert r.issues == []
    assert r.ok and r.layer is None


# (xdl, layer, code, step, attribute, object_id, exact message)
CASES = [
    ('<XDL><Synthesis><Procedure><Stir vessel="beaker_A" time="3 s"/></Synthesis></XDL>', "syntax",
     "malformed_xml", 0, None, None,
     "document: malformed XML: mismatched tag: line 1, column 65"),
    (doc('<Add vessel="beaker_A" reagent="w" volume="1 mL"/>', '<Shake vessel="beaker_A" time="3 s"/>'), "syntax",
     "unknown_tag", 2, None, None,
     "step 2 (Shake): unknown operator <Shake>; permitted operators are Add, Transfer, Stir, HeatChill, "
     "CleanVessel, Move"),
    (doc('<stir vessel="beaker_A" time="3 s"/>'), "syntax", "unknown_tag", 1, None, None,
     "step 1 (stir): unknown operator <stir>; permitted operators are Add, Transfer, Stir, HeatChill, "
     "CleanVessel, Move (tags are case-sensitive: did you mean <Stir>?)"),
    (doc('<Transfer to_vessel="flask_A" volume="10 mL"/>'), "syntax", "missing_attribute", 1, "from_vessel", None,
     "step 1 (Transfer): missing required attribute from_vessel"),
    (doc('<Move object="flask_A" place="G1" to_vessel="flask_B"/>'), "syntax", "unknown_attribute", 1, "to_vessel", None,
     "step 1 (Move): unknown attribute to_vessel; Move takes object, place"),
    (doc('<Add vessel="beaker_A" reagent="w" volume="10 gallons"/>'), "syntax", "bad_value", 1, "volume", None,
     "step 1 (Add): attribute volume: cannot parse volume '10 gallons': unknown unit 'gallons', expected a "
     "volume such as '10 mL'"),
    (doc('<Move object="flask_A" place="G13"/>'), "syntax", "bad_value", 1, "place", "G13",
     "step 1 (Move): attribute place: 'G13' is neither a grid cell G1..G12 nor a station (stirrer, scale)"),
    (doc('<Stir vessel="flask_C" time="30 s"/>'), "existence", "unknown_object", 1, "vessel", "flask_C",
     "step 1 (Stir): vessel flask_C is not in the inventory"),
    (doc('<Add vessel="beaker_A" reagent="w" volume="1 mL"/>', '<Transfer from_vessel="beaker_A" '
         'to_vessel="tube_D" volume="1 mL"/>'), "existence", "unknown_object", 2, "to_vessel", "tube_D",
     "step 2 (Transfer): to_vessel tube_D is not in the inventory"),
    (doc('<Move object="flask_A" place="G1"/>', '<Stir vessel="beaker_A" time="1 min"/>'), "feasibility",
     "empty_vessel", 2, "vessel", "beaker_A", "step 2 (Stir): cannot stir empty vessel beaker_A"),
    (doc('<HeatChill vessel="flask_A" temp="60 °C" time="5 min"/>'), "feasibility", "empty_vessel", 1, "vessel",
     "flask_A", "step 1 (HeatChill): cannot heat or chill empty vessel flask_A"),
    (doc('<Transfer from_vessel="beaker_A" to_vessel="flask_A" volume="5 mL"/>'), "feasibility", "empty_vessel", 1,
     "from_vessel", "beaker_A", "step 1 (Transfer): cannot transfer from empty vessel beaker_A"),
    # emptied by CleanVessel in step 1, so step 2 pours from an empty vessel
    (doc('<CleanVessel vessel="beaker_B"/>', '<Transfer from_vessel="beaker_B" to_vessel="flask_A" volume="5 mL"/>'),
     "feasibility", "empty_vessel", 2, "from_vessel", "beaker_B",
     "step 2 (Transfer): cannot transfer from empty vessel beaker_B"),
    (doc('<Transfer from_vessel="tube_A" to_vessel="flask_A" volume="12 mL"/>'), "feasibility",
     "insufficient_volume", 1, "volume", "tube_A", "step 1 (Transfer): cannot transfer 12 mL from tube_A: it holds 10 mL"),
    (doc('<Add vessel="tube_A" reagent="water" volume="5.5 mL"/>'), "feasibility", "overfill", 1, "volume", "tube_A",
     "step 1 (Add): adding 5.5 mL would overfill tube_A (10 of 15 mL)"),
    (doc('<Transfer from_vessel="beaker_B" to_vessel="tube_A" volume="6 mL"/>'), "feasibility", "overfill", 1,
     "to_vessel", "tube_A", "step 1 (Transfer): transferring 6 mL would overfill tube_A (10 of 15 mL)"),
    (doc('<Transfer from_vessel="beaker_B" to_vessel="beaker_B" volume="6 mL"/>'), "feasibility", "same_vessel", 1,
     "to_vessel", "beaker_B", "step 1 (Transfer): cannot transfer beaker_B into itself"),
    (doc('<HeatChill vessel="beaker_B" temp="400 °C" time="5 min"/>'), "feasibility", "out_of_range", 1, "temp",
     "beaker_B", "step 1 (HeatChill): temp 400 °C is out of range [-20, 150] °C"),
    (doc('<Stir vessel="beaker_B" time="30 s" stir_speed="5000 RPM"/>'), "feasibility", "out_of_range", 1,
     "stir_speed", "beaker_B", "step 1 (Stir): stir_speed 5000 RPM is out of range [50, 1500] RPM"),
    (doc('<Stir vessel="beaker_B" time="3 h"/>'), "feasibility", "out_of_range", 1, "time", "beaker_B",
     "step 1 (Stir): time 10800 s is out of range [1, 7200] s"),
    (doc('<Add vessel="beaker_A" reagent="water" volume="0 mL"/>'), "feasibility", "out_of_range", 1, "volume",
     "beaker_A", "step 1 (Add): volume 0 mL must be positive"),
    (doc('<Move object="stirrer" place="G1"/>'), "feasibility", "fixed_equipment", 1, "object", "stirrer",
     "step 1 (Move): cannot move fixed equipment stirrer"),
    (doc('<Add vessel="box_A" reagent="water" volume="5 mL"/>'), "feasibility", "not_a_vessel", 1, "vessel", "box_A",
     "step 1 (Add): vessel box_A is not a vessel (it holds no liquid)"),
    (doc('<Stir vessel="scale" time="5 s"/>'), "feasibility", "not_a_vessel", 1, "vessel", "scale",
     "step 1 (Stir): vessel scale is fixed equipment, not a vessel"),
]


@pytest.mark.parametrize(("text", "layer", "code", "step", "attr", "oid", "message"), CASES)
def test_each_error_class_has_its_exact_message(
    text: str, layer: str, code: str, step: int, attr: str | None, oid: str | None, message: str
) -> None:
    r = validate(text, INV)
    assert not r.ok
    assert [i.message for i in r.issues] == [message]
    (issue,) = r.issues
    assert (issue.layer, issue.code, issue.step, issue.attribute, issue.object_id) == (layer, code, step, attr, oid)


def test_layers_stop_at_the_first_failing_one_and_report_all_of_it() -> None:
    # a syntax error and an unknown object: only the syntax layer reports
    r = validate(doc('<Stir vessel="nope_Z" time="3 s" speed="1"/>', '<Stir vessel="beaker_B" time="x"/>'), INV)
    assert [(i.layer, i.code, i.step) for i in r.issues] == [
        ("syntax", "unknown_attribute", 1),
        ("syntax", "bad_value", 2),
    ]
    # two feasibility errors in one protocol: both reported, in step order
    r = validate(doc('<Stir vessel="beaker_A" time="3 s"/>', '<HeatChill vessel="flask_A" temp="20 C" time="3 s"/>'),
                 INV)
    assert [i.message for i in r.issues] == [
        "step 1 (Stir): cannot stir empty vessel beaker_A",
        "step 2 (HeatChill): cannot heat or chill empty vessel flask_A",
    ]


def test_paper_table2_attribute_swap_reports_both_problems() -> None:
    r = validate(doc('<Move object="flask_A" to_vessel="flask_B"/>'), INV)
    assert [i.message for i in r.issues] == [
        "step 1 (Move): unknown attribute to_vessel; Move takes object, place",
        "step 1 (Move): missing required attribute place",
    ]


def test_hardware_component_not_in_inventory() -> None:
    text = ('<XDL><Synthesis><Hardware><Component id="vial_C" type="vial"/></Hardware><Reagents/><Procedure>'
            '<Stir vessel="beaker_B" time="3 s"/></Procedure></Synthesis></XDL>')
    r = validate(text, INV)
    assert [i.message for i in r.issues] == ["document: hardware component vial_C is not in the inventory"]


def test_unknown_inventory_kind_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="unknown labware kind 'jar'; known: beaker, bottle, box, flask, tube, vial"):
        validate(doc('<Stir vessel="jar_A" time="3 s"/>'), (InventoryItem(id="jar_A", kind="jar"),))
