"""The structured parser on SOP-style writing (issue 6, the mechanisms added while tuning on the sop split's seeds 0-3):
unusual unit spellings, enumerated steps, role nouns before ids, order markers ("beforehand", "having first",
"prior to"), coordination ("... and 2 mL of water to flask_B", "at the same speed"), two places in one clause,
tool phrases and adjectives between a determiner and a kind. Written by hand, one mechanism per case."""

from __future__ import annotations

import pytest

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Step, Stir, Transfer
from services.llm.listing import split_enumeration
from services.llm.nlnorm import normalise
from services.llm.parser import StructuredParser

INV = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=10.0, reagent="water"),
       InventoryItem(id="tube_C", kind="tube", volume_ml=5.0, reagent="water"),
       InventoryItem(id="flask_B", kind="flask"), InventoryItem(id="bottle_D", kind="bottle"),
       InventoryItem(id="box_A", kind="box"))
P = StructuredParser()
B, T, F = "beaker_A", "tube_C", "flask_B"


@pytest.mark.parametrize(("text", "want"), [
    ("stir it for 00:02:30 at 600 rev min-1", "stir it for 150 s at 600 rpm"),
    ("mix for 2:30 min at 300 min^-1, then 500 rev·min⁻¹", "mix for 150 s at 300 rpm, then 500 rpm"),
    ("add 1.6E1 ml, 1.5 x 10^1 mL and 0.01 L", "add 16 ml, 15 ml and 0.01 l"),
    ("heat to 60 oC for 2m30s, then for 7m", "heat to 60 °c for 150 s, then for 7 min"),
    ("add 3M HCl", "add 3m hcl"),
    ("from the donor vessel Beaker A into receiver flask-B", "from beaker_A into flask_B"),
    ("heat tube (C)", "heat tube_C"),
    ("rinse it (solvent: acetone), add buffer soln. (8 mls)", "rinse it (acetone), add buffer solution (8 mls)"),
    ("stir it in a second step for a second", "stir it in a second step for 1 second"),
])
def test_normalise_sop_spellings(text: str, want: str) -> None:
    assert normalise(text) == want


@pytest.mark.parametrize(("text", "want"), [
    ("procedure: a) clean tube_A b) flush bottle_B", "procedure: ; clean tube_A ; flush bottle_B"),
    ("(i) add 5 ml (ii) stir it (iii) move it", " ; add 5 ml ; stir it ; move it"),
    ("#1 stir for 2 s; #2 heat it", " ; stir for 2 s; ; heat it"),
    ("step 1 - stir it step 2 - heat it", " ; stir it ; heat it"),
    ("1. move it to cell 2. 2. stir it", " ; move it to cell 2. ; stir it"),  # "cell 2." is a place, not label 2
    ("heat it to 5 c. b. stir it", "heat it to 5 c. b. stir it"),  # no list without its first label
])
def test_enumerations_split_in_sequence_only(text: str, want: str) -> None:
    assert " ".join(split_enumeration(text).split()) == " ".join(want.split())


S10, M4 = Stir(vessel=B, time_s=10.0), Move(object=B, place="G4")


@pytest.mark.parametrize(("text", "steps"), [
    ("Protocol - a) Park beaker_A at the stirring station b) Apply stirring to tube_C 230s, 200 rev min-1",
     [Move(object=B, place="stirrer"), Stir(vessel=T, time_s=230.0, stir_speed_rpm=200.0)]),
    ("Aspirate 2 mL from source vessel beaker_A and dispense it into the receiving vessel flask_B",
     [Transfer(from_vessel=B, to_vessel=F, volume_ml=2.0)]),
    ("Fill flask_B with 4 mL taken from vessel beaker_A", [Transfer(from_vessel=B, to_vessel=F, volume_ml=4.0)]),
    ("Stir beaker_A for 10 s; afterwards, cool said beaker to 5 oC (3m)",
     [S10, HeatChill(vessel=B, temp_c=5.0, time_s=180.0)]),
    ("Move beaker_A to G4; beforehand, stir it for 10 s", [S10, M4]),
    ("Move beaker_A to G4, having first stirred it for 10 s", [S10, M4]),
    ("Move beaker_A to G4 (stir it for 10 s beforehand)", [S10, M4]),
    ("Stir beaker_A for 10 s prior to moving it to G4", [S10, M4]),
    ("Stir beaker_A for 10 s. In a second step, move it to G4.", [S10, M4]),
    ("Start by stirring beaker_A for 10 s, and finish by moving it to G4", [S10, M4]),
    ("Add 3 mL of brine and 2 mL of water to flask_B",
     [Add(vessel=F, reagent="brine", volume_ml=3.0), Add(vessel=F, reagent="water", volume_ml=2.0)]),
    ("Stir beaker_A for 10 s at 300 rpm, then stir tube_C for 20 s at the same speed",
     [Stir(vessel=B, time_s=10.0, stir_speed_rpm=300.0), Stir(vessel=T, time_s=20.0, stir_speed_rpm=300.0)]),
    ("Move beaker_A from G1 to G3", [Move(object=B, place="G3")]),
    ("Using a pipette, transfer 3 mL from beaker_A to flask_B", [Transfer(from_vessel=B, to_vessel=F, volume_ml=3.0)]),
    ("Clean beaker_A with a brush", [CleanVessel(vessel=B)]),
    ("Wash tube_C with acetone ahead of re-use", [CleanVessel(vessel=T, solvent="acetone")]),
    ("Add 2 mL of water to the empty flask", [Add(vessel=F, reagent="water", volume_ml=2.0)]),
    ("Add 4 mL of sat. NaCl (brine) and 2 mL of assay buffer to flask_B",
     [Add(vessel=F, reagent="brine", volume_ml=4.0), Add(vessel=F, reagent="buffer", volume_ml=2.0)]),
    ("Stir beaker_A for 15 s at 5 Hz", [Stir(vessel=B, time_s=15.0, stir_speed_rpm=300.0)]),
    ("Would you mind keeping tube_C at 333.15 K for 00:00:20?", [HeatChill(vessel=T, temp_c=60.0, time_s=20.0)]),
])
def test_sop_sentences(text: str, steps: list[Step]) -> None:
    assert P.generate(text, INV) == steps
