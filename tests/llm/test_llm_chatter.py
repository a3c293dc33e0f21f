"""Conversational normalisation (``services/llm/chatter.py``, issue 6, mechanisms added while tuning on the
chatty split's seeds 0-3): corrections, restated quantities, negated alternatives, request frames, back references.
Hand-written."""

from __future__ import annotations

import pytest

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Stir, Transfer
from services.llm.chatter import converse
from services.llm.parser import StructuredParser

INV = tuple(InventoryItem(id=i, kind=i.split("_")[0], volume_ml=v) for i, v in
            [("beaker_A", 50.0), ("flask_B", 0.0), ("tube_A", 10.0), ("box_A", 0.0)])
P = StructuredParser()


@pytest.mark.parametrize(("text", "want"), [
    ("pour 6, sorry, 7 ml out of it into flask_B (not flask_C)", "pour 7 ml out of it into flask_B"),
    ("put 7 ml, actually make that 8 ml of water into it", "put 8 ml of water into it"),
    ("move 6... no, 8 ml", "move 8 ml"),
    ("keep it at 4 - scratch that - 6 °c", "keep it at 6 °c"),
    ("heat it to 40 °c for 5 s, wait, no, 6 s", "heat it to 40 °c for 6 s"),
    ("pour 11 cc (correction: 9 cc) into it", "pour 9 cc into it"),
    ("add 5 ml of water, sorry, 6 ml of water to beaker_A", "add 6 ml of water to beaker_A"),
    ("move it to beaker_C, sorry, beaker_A", "move it to beaker_A"),
    ("hold it for 900 seconds, i.e. 0.25 hour", "hold it for 900 seconds"),
    ("stir it for 360 s (that's 6 minutes)", "stir it for 360 s"),
    ("stir it for about 0.5 minute - exactly 30 s", "stir it for 30 s"),
    ("stir beaker_A, not flask_B, for 3 s", "stir beaker_A for 3 s"),
    ("stir beaker_A rather than beaker_B for 3 s", "stir beaker_A for 3 s"),
    ("add 5 ml to - not beaker_C, beaker_A", "add 5 ml to beaker_A"),
    ("it would be great if you could basically go ahead and clean beaker_A", "clean beaker_A"),
    ("okay so the plan is to stir beaker_A for 3 s. that's all.", "stir beaker_A for 3 s."),
    ("then the same 1 should be cleaned", "then it should be cleaned"),
    ("pour 5 ml out of the flask from before", "pour 5 ml out of the flask"),
    ("i want 5 ml of what's in beaker_A to go into flask_B", "i want 5 ml from beaker_A to go into flask_B"),
    ("flask_B should end up with 5 ml of water in it", "flask_B should end up with 5 ml of water"),
    ("rinse it (use a splash of acetone)", "rinse it with acetone"),
])
def test_converse_rewrites_to_the_plain_form(text: str, want: str) -> None:
    assert converse(text) == want


@pytest.mark.parametrize("text", [
    "stir it for 10 s and then 20 s at 300 rpm",  # two values, no correction marker: both kept
    "stir it for 90 s (at 300 rpm)",  # a parenthesis of another kind: not a restatement
    "stir it for 90 s, i.e. 2 minutes",  # different values: not a restatement, left for the parser to refuse
    "so that it dissolves, stir it",
    "heat it to 40 °c for 16 s then transfer 13 ml",  # "transfer" ends in "er", which is no correction
])
def test_converse_leaves_what_is_not_chatter(text: str) -> None:
    assert converse(text) == text


@pytest.mark.parametrize(("text", "steps"), [
    ("Hey - I need flask_B stirred, say 300 rpm, for about half a minute - exactly 30 s.",
     [Stir(vessel="flask_B", time_s=30.0, stir_speed_rpm=300.0)]),
    ("Could you add 5, sorry, 6 mL of water to beaker_A (not beaker_C)? Then pour 1 mL from it into tube_A, and "
     "flask_B should end up with 2 mL from the former.",
     [Add(vessel="beaker_A", reagent="water", volume_ml=6.0),
      Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=1.0),
      Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=2.0)]),
    ("Basically tube_A should sit at 60 degrees C for 90 seconds, i.e. a minute and a half, and then that one "
     "goes onto the stir plate. That's all.",
     [HeatChill(vessel="tube_A", temp_c=60.0, time_s=90.0), Move(object="tube_A", place="stirrer")]),
    ("So, I want 4 mL of what's in beaker_A to go into flask_B, after which I need the latter cleaned (use "
     "a bit of acetone).",
     [Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=4.0),
      CleanVessel(vessel="flask_B", solvent="acetone")]),
    ("Pour 3 mL from beaker_A into tube_A, then take 1 mL from flask_B and put it in the latter.",
     [Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=3.0),
      Transfer(from_vessel="flask_B", to_vessel="tube_A", volume_ml=1.0)]),
    ("We need to transfer 4 mL from beaker_A into flask_B - no, sorry, into tube_A.",
     [Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=4.0)]),
    ("Please make sure flask_B gets 2 mL of water, erm, 3 mL actually.",
     [Add(vessel="flask_B", reagent="water", volume_ml=3.0)]),
    ("Add 2 mL of acetone to flask_B; actually, make it 4 mL.", [Add(vessel="flask_B", reagent="acetone", volume_ml=4.0)]),
    ("Add 8 mL of buffer to tube_A - no, not 8, 9 mL.", [Add(vessel="tube_A", reagent="buffer", volume_ml=9.0)]),
    ("Move box_A to G9. Oh wait, G10, sorry.", [Move(object="box_A", place="G10")]),
    ("Can you chill tube_A down to 4 °C for a minute? Not flask_B, tube_A.",
     [HeatChill(vessel="tube_A", temp_c=4.0, time_s=60.0)]),
    ("Transfer 5 mL from beaker_A to tube_A, and the same again into flask_B.",
     [Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=5.0),
      Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=5.0)]),
    ("Now, beaker_A. Stir it for 6 s at 800 rpm.", [Stir(vessel="beaker_A", time_s=6.0, stir_speed_rpm=800.0)]),
    ("Give flask_B a wash with water - the same vessel then gets 4 mL of hexane.",
     [CleanVessel(vessel="flask_B", solvent="water"), Add(vessel="flask_B", reagent="hexane", volume_ml=4.0)]),
    ("Transfer 3 mL from beaker_A to flask_B, not to tube_A.",
     [Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=3.0)]),
    ("Would it be possible to gently stir flask_B for 11 s?", [Stir(vessel="flask_B", time_s=11.0)]),
    ("Is it possible to have beaker_A cleaned with water?", [CleanVessel(vessel="beaker_A", solvent="water")]),
    ("If it's not too much trouble, I'd appreciate it if you'd cool tube_A to 5 °C for 8 s.",
     [HeatChill(vessel="tube_A", temp_c=5.0, time_s=8.0)]),
])
def test_chatty_requests_parse(text: str, steps: list) -> None:
    assert P.generate(text, INV) == steps
