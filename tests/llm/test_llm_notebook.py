"""Lab-notebook discourse the structured parser reads: line lists, asides, headings, arrows, sign-offs,
sentence-initial "After X, Y", "the former/latter", device settings, and steps that only repeat a slot."""

from __future__ import annotations

import pytest

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Stir, Transfer
from services.llm.backend import GenerationError
from services.llm.nlnorm import normalise
from services.llm.parser import StructuredParser

INV = [InventoryItem(id="beaker_A", kind="beaker", volume_ml=20.0, reagent="water"),
       InventoryItem(id="flask_B", kind="flask", volume_ml=10.0, reagent="water"),
       InventoryItem(id="tube_C", kind="tube", volume_ml=5.0, reagent="water"),
       InventoryItem(id="box_D", kind="box")]
A, B, C = "beaker_A", "flask_B", "tube_C"

CASES = [
    ("• Stir tube C (800 revs/min, 21 s)\n• The tube has to be topped up with 3 ml of brine\n• Shake it for 5 secs",
     [Stir(vessel=C, time_s=21, stir_speed_rpm=800), Add(vessel=C, reagent="brine", volume_ml=3),
      Stir(vessel=C, time_s=5)]),
    ("Pour 4 mL from beaker A into flask B (the one with the blue tag), then stir it for 3 s",
     [Transfer(from_vessel=A, to_vessel=B, volume_ml=4), Stir(vessel=B, time_s=3)]),
    ("Move box D (the clean one) to G9", [Move(object="box_D", place="G9")]),
    ("Flush tube C (EtOH)", [CleanVessel(vessel=C, solvent="ethanol")]),
    ("Quick one: tip 5 millilitres from beaker A into flask B. Thanks a lot.",
     [Transfer(from_vessel=A, to_vessel=B, volume_ml=5)]),
    ("Clean tube C with a little acetone. Cheers.", [CleanVessel(vessel=C, solvent="acetone")]),
    ("Tube C <- 5 mL of buffer; it -> flask B, 2 mls; flask B → cell 4",
     [Add(vessel=C, reagent="buffer", volume_ml=5), Transfer(from_vessel=C, to_vessel=B, volume_ml=2),
      Move(object=B, place="G4")]),
    ("Six mL: beaker A → flask B", [Transfer(from_vessel=A, to_vessel=B, volume_ml=6)]),
    ("Rinse beaker A (H2O); after keeping flask B at 14 ºC for 540 s, charge it with 2 ml of ethanol.",
     [CleanVessel(vessel=A, solvent="water"), HeatChill(vessel=B, temp_c=14, time_s=540),
      Add(vessel=B, reagent="ethanol", volume_ml=2)]),
    ("Clean tube C. Heat flask B to 50 °C for 10 s, but before that, add 5 mL of water to it.",
     [CleanVessel(vessel=C), Add(vessel=B, reagent="water", volume_ml=5), HeatChill(vessel=B, temp_c=50, time_s=10)]),
    ("Clean tube C. Before heating flask B to 50 °C for 10 s, add 5 mL of water to it.",
     [CleanVessel(vessel=C), Add(vessel=B, reagent="water", volume_ml=5), HeatChill(vessel=B, temp_c=50, time_s=10)]),
    ("Heat flask B to 50 °C for 10 s after you have added 5 mL of water to it.",
     [Add(vessel=B, reagent="water", volume_ml=5), HeatChill(vessel=B, temp_c=50, time_s=10)]),
    ("Pour 5 mL from beaker A into flask B, then clean the former",
     [Transfer(from_vessel=A, to_vessel=B, volume_ml=5), CleanVessel(vessel=A)]),
    ("Set the stirrer to 300 rpm and stir flask B for 10 s", [Stir(vessel=B, time_s=10, stir_speed_rpm=300)]),
    ("Transfer 2 mL from flask B to tube C; tube C should then be stirred for 5 s",
     [Transfer(from_vessel=B, to_vessel=C, volume_ml=2), Stir(vessel=C, time_s=5)]),
    ("Add ethanol (5 mL) to flask B", [Add(vessel=B, reagent="ethanol", volume_ml=5)]),
    ("Dispense 7½ mL of buffer into tube C", [Add(vessel=C, reagent="buffer", volume_ml=7.5)]),
    ("Move beaker A to cell no. 9", [Move(object=A, place="G9")]),
    ("Beaker A: 5 mL water in, stir 10 s, then to G2",
     [Add(vessel=A, reagent="water", volume_ml=5), Stir(vessel=A, time_s=10), Move(object=A, place="G2")]),
    ("Wash beaker A with acetone, then with water",
     [CleanVessel(vessel=A, solvent="acetone"), CleanVessel(vessel=A, solvent="water")]),
    ("Stir flask B for 20 seconds; do this at 500 rpm", [Stir(vessel=B, time_s=20, stir_speed_rpm=500)]),
    ("Withdraw 6 ml from beaker A and deliver it into tube C", [Transfer(from_vessel=A, to_vessel=C, volume_ml=6)]),
    ("Clean tube C; 6 cm3 is withdrawn from beaker A and delivered into it",
     [CleanVessel(vessel=C), Transfer(from_vessel=A, to_vessel=C, volume_ml=6)]),
    ("Keep flask B at 20℃ for 6 sec", [HeatChill(vessel=B, temp_c=20, time_s=6)]),
    ("Add 3 mL of sat. brine to tube C", [Add(vessel=C, reagent="brine", volume_ml=3)]),
    ("Put beaker A on the scales", [Move(object=A, place="scale")]),
]


@pytest.mark.parametrize(("text", "steps"), CASES)
def test_notebook_discourse(text: str, steps: list) -> None:
    assert StructuredParser().generate(text, INV) == steps


def test_headings_and_asides_carry_nothing_but_objects_and_quantities_stay() -> None:
    assert normalise("Morning! For today's run: stir beaker A for 3 s") == "morning! ; stir beaker_A for 3 s"
    assert normalise("flask B: 5 mL water") == "flask_B: 5 ml water"
    assert normalise("line one\n- line two\n* line three") == "line 1 ; line 2 ; line 3"


@pytest.mark.parametrize("text", ["paint beaker_A (it is the one with the blue tag)", "Thanks!",
                                  "Stir beaker A for 3 s, then clean the former"])
def test_what_cannot_be_read_is_still_refused(text: str) -> None:
    with pytest.raises(GenerationError):
        StructuredParser().generate(text, INV)
