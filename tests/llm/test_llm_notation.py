"""Mechanisms added while tuning on the structures split's seeds 0-3 (issue 6): written notation
(``services/llm/notation.py``:
key-value records, titles, prime and mm:ss times, decimal commas, unit abbreviation dots, row/column cells,
arrows as "to" or as separators) and the parser's coordination and order words (reagent ellipsis, "twice",
subject ellipsis, "having ...", "but only after", "as soon as", a solvent repeated after "then"). Written by
hand, one mechanism per case."""

from __future__ import annotations

import pytest

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Stir, Transfer
from services.llm.nlnorm import normalise
from services.llm.notation import arrows, rewrite_notation, rewrite_phrases
from services.llm.parser import StructuredParser

INV = tuple(InventoryItem(id=i, kind=i.split("_")[0], volume_ml=v) for i, v in
            [("beaker_A", 50.0), ("flask_B", 0.0), ("tube_A", 10.0), ("box_A", 0.0)])
P = StructuredParser()


@pytest.mark.parametrize(("text", "out"), [
    ("Stir | vessel: flask_B | t (s): 20 | rpm: 300", "stir flask_B for 20 s at 300 rpm"),
    ("(a) Add — into: tube_A; what: water; vol (mL): 7,5", "add 7.5 mL of water to tube_A"),
    ("Cool: vessel = beaker_A, T = 7 °C, duration = 25 s", "cool beaker_A at 7 °C for 25 s"),
    ("Heat | vessel: beaker_A | T (°C): 60 | time (min): 1.5", "heat beaker_A at 60 °C for 1.5 min"),
    ("Liquid transfer - source: beaker_A | to: flask_B | V: 4 mL", "transfer 4 mL from beaker_A to flask_B"),
    ("Rinse — vessel: tube_A", "rinse tube_A"),
    ("Run 12 - dilution\nMove: object: box_A; to: G4", "move box_A to G4"),
    ("stir it for 1′30″ and then 2'05\"", "stir it for 90 s and then 125 s"),
    ("for 01:30 (mm:ss)", "for 90 s"),
    ("add 10,0 mL, not 1,500 cells", "add 10.0 mL, not 1,500 cells"),
    ("stir for 20 sec. at 300 rpm. Then add 5 ml. Milli-Q water", "stir for 20 sec at 300 rpm. Then add 5 ml Milli-Q water"),
    ("move it to row 2, column 3", "move it to G7"),
    ("put it in G9 (row 3, column 1)", "put it in G9"),
    ("add ethanol (5.0 mL, 85.5 mmol) at 300 1/min and 60 C°", "add ethanol (5.0 mL) at 300 rpm and 60 °C"),
    ("H₂O, abs. ethanol, sat. aq. NaCl", "H2O, absolute ethanol, sat. aqueous NaCl"),
])
def test_notation(text: str, out: str) -> None:
    assert rewrite_notation(text) == out


def test_a_first_line_that_names_something_is_not_a_title() -> None:
    assert rewrite_notation("clean tube_A\nstir beaker_A for 5 s") == "clean tube_A\nstir beaker_A for 5 s"


@pytest.mark.parametrize(("text", "out"), [
    ("beaker_A -> flask_B, 5 mL", "beaker_A to flask_B, 5 mL"),
    ("6 mL: beaker B → bottle B", "6 mL: beaker B to bottle B"),
    ("- It -> grid position G2", "- It to grid position G2"),
    ("clean beaker_A -> stir flask_B for 2 s", "clean beaker_A ; stir flask_B for 2 s"),
    ("5 mL water into flask_B > the same flask stirred for 4 s", "5 mL water into flask_B ; the same flask stirred for 4 s"),
    ("stir it for 3 s => box_A to G4", "stir it for 3 s ; box_A to G4"),
])
def test_arrows(text: str, out: str) -> None:
    assert arrows(text) == out


def test_phrases() -> None:
    assert rewrite_phrases("acetone-rinse the same beaker") == "rinse the same beaker with acetone"
    assert rewrite_phrases("an ethanol rinse of flask_B") == "rinse flask_B with ethanol"
    assert rewrite_phrases("a 5 ml portion of water into it, slowly") == "a 5 ml of water into it,"
    assert rewrite_phrases("x, and only then y; z, but only after w") == "x, and then y; z, but after w"
    assert "once" in rewrite_phrases("as soon as it is done")


ADD = Add(vessel="flask_B", reagent="water", volume_ml=5.0)


@pytest.mark.parametrize(("text", "steps"), [
    ("add 5 mL of water to flask_B and 3 mL to tube_A", [ADD, Add(vessel="tube_A", reagent="water", volume_ml=3.0)]),
    ("rinse tube_A twice with acetone", [CleanVessel(vessel="tube_A", solvent="acetone")] * 2),
    ("tube_A was heated to 40 °C for 5 s, then topped up with 2 mL from beaker_A",
     [HeatChill(vessel="tube_A", temp_c=40.0, time_s=5.0),
      Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=2.0)]),
    ("Stir tube_A for 2 s. Having moved box_A to G4, add 5 mL of water to flask_B",
     [Stir(vessel="tube_A", time_s=2.0), Move(object="box_A", place="G4"), ADD]),
    ("stir flask_B for 3 s, but only after adding 5 mL of water to flask_B", [ADD, Stir(vessel="flask_B", time_s=3.0)]),
    ("As soon as 5 mL of water has been added to flask_B, move box_A to G2", [ADD, Move(object="box_A", place="G2")]),
    ("rinse tube_A with acetone and then with water, then rinse beaker_A with water",
     [CleanVessel(vessel="tube_A", solvent="acetone"), CleanVessel(vessel="tube_A", solvent="water"),
      CleanVessel(vessel="beaker_A", solvent="water")]),
    ("bring tube_A to 1 °C for 7 s, then to 44 °C for 5 s, then cool beaker_A to 9 °C for 3 s",
     [HeatChill(vessel="tube_A", temp_c=1.0, time_s=7.0), HeatChill(vessel="tube_A", temp_c=44.0, time_s=5.0),
      HeatChill(vessel="beaker_A", temp_c=9.0, time_s=3.0)]),
    ("stir tube_A for 11 s, then again for 12 s, then return box_A to G10",
     [Stir(vessel="tube_A", time_s=11.0), Stir(vessel="tube_A", time_s=12.0), Move(object="box_A", place="G10")]),
    ("add 5 mL of water to flask_B (stir tube_A for 13 s, speed 500 rpm first)",
     [Stir(vessel="tube_A", time_s=13.0, stir_speed_rpm=500.0), ADD]),
    ("tube_A: heat to 40 °C for 5 s, then rinse, then water-rinse it",
     [HeatChill(vessel="tube_A", temp_c=40.0, time_s=5.0), CleanVessel(vessel="tube_A"),
      CleanVessel(vessel="tube_A", solvent="water")]),
    ("tube_A was stirred for 7 s at 800 rotations/min. Beaker_A was kept at 16 °C for 6 s",
     [Stir(vessel="tube_A", time_s=7.0, stir_speed_rpm=800.0), HeatChill(vessel="beaker_A", temp_c=16.0, time_s=6.0)]),
    ("To flask_B was added water (5.0 mL, 278 mmol) and the mixture was stirred for 4 s",
     [ADD, Stir(vessel="flask_B", time_s=4.0)]),
    ("Add | vessel: flask_B | reagent: dH2O | vol (mL): 5\nMove - object: box_A; to: the stirrer (G8)",
     [ADD, Move(object="box_A", place="stirrer")]),
])
def test_parser(text: str, steps: list) -> None:
    assert P.generate(text, INV) == steps, normalise(text)
