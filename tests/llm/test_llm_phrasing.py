"""The structured parser on sentence shapes that its slots, not its verb list, must carry: operator from the
slots present, clause splitting on connectives, cataphora, slots completed by the next clause, descriptions
("the liquid in beaker_A"), unit spellings and cell nouns. Written by hand, one mechanism per case."""

from __future__ import annotations

import pytest

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Stir, Transfer
from services.llm.backend import GenerationError
from services.llm.nlnorm import normalise
from services.llm.parser import StructuredParser
from services.llm.slots import split_clauses

INV = tuple(InventoryItem(id=i, kind=i.split("_")[0], volume_ml=v) for i, v in
            [("beaker_A", 50.0), ("beaker_B", 0.0), ("flask_B", 0.0), ("tube_A", 10.0), ("bottle_A", 100.0),
             ("box_A", 0.0)])
P = StructuredParser()


@pytest.mark.parametrize(("text", "steps"), [
    # the operator follows from the slots when the verb is unknown or absent
    ("beaker_B needs 4 mL of brine", [Add(vessel="beaker_B", reagent="brine", volume_ml=4.0)]),
    ("flask_B gets 5 mL from beaker_A", [Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=5.0)]),
    ("let tube_A sit at 4 C for 30 s", [HeatChill(vessel="tube_A", temp_c=4.0, time_s=30.0)]),
    ("give tube_A a twirl for 12 s at 400 revolutions per min",
     [Stir(vessel="tube_A", time_s=12.0, stir_speed_rpm=400.0)]),
    ("box_A belongs on square 3", [Move(object="box_A", place="G3")]),
    ("get the box over to the weighing scale", [Move(object="box_A", place="scale")]),
    # connectives that carry no step are dropped; "first" in a later clause moves it forward
    ("add 2 mL of water to beaker_B; when that is done, stir it for 5 s",
     [Add(vessel="beaker_B", reagent="water", volume_ml=2.0), Stir(vessel="beaker_B", time_s=5.0)]),
    ("add 2 mL water to beaker_B, but first wash it with ethanol",
     [CleanVessel(vessel="beaker_B", solvent="ethanol"), Add(vessel="beaker_B", reagent="water", volume_ml=2.0)]),
    ("1) add 5 mL of water to beaker_B 2) stir it for 10 s",
     [Add(vessel="beaker_B", reagent="water", volume_ml=5.0), Stir(vessel="beaker_B", time_s=10.0)]),
    # cataphora and subordinate clauses
    ("before you stir it for 20 s, add 5 mL of water to beaker_B",
     [Add(vessel="beaker_B", reagent="water", volume_ml=5.0), Stir(vessel="beaker_B", time_s=20.0)]),
    ("beaker_B should be stirred for 10 seconds after 5 mL of brine has been added to it",
     [Add(vessel="beaker_B", reagent="brine", volume_ml=5.0), Stir(vessel="beaker_B", time_s=10.0)]),
    # a clause completed by the next one
    ("heat flask_B to 45 degrees centigrade and keep it there for 2 min",
     [HeatChill(vessel="flask_B", temp_c=45.0, time_s=120.0)]),
    ("take 3 mL out of bottle_A and put it in beaker_B",
     [Transfer(from_vessel="bottle_A", to_vessel="beaker_B", volume_ml=3.0)]),
    # descriptions of a vessel's contents take the vessel's role
    ("decant 10 mL of the liquid in bottle_A into beaker B",
     [Transfer(from_vessel="bottle_A", to_vessel="beaker_B", volume_ml=10.0)]),
    ("add 3 mL of methanol to the solution in flask_B", [Add(vessel="flask_B", reagent="methanol", volume_ml=3.0)]),
    # prepositional phrases before the verb, gapping with a shared solvent
    ("from bottle_A, pour 4 mL into flask_B", [Transfer(from_vessel="bottle_A", to_vessel="flask_B", volume_ml=4.0)]),
    ("using acetone, rinse beaker_A", [CleanVessel(vessel="beaker_A", solvent="acetone")]),
    ("wash beaker_A and flask_B with acetone",
     [CleanVessel(vessel="beaker_A", solvent="acetone"), CleanVessel(vessel="flask_B", solvent="acetone")]),
    # "a" after a kind is an article unless it is an id
    ("give the bottle a stir for 3 s", [Stir(vessel="bottle_A", time_s=3.0)]),
    # quantities: compound times, other scales, leading decimal point
    ("warm the bottle to 122 °F for 1 min 30 s", [HeatChill(vessel="bottle_A", temp_c=50.0, time_s=90.0)]),
    ("add .5 mL of water to tube_A", [Add(vessel="tube_A", reagent="water", volume_ml=0.5)]),
    ("stir beaker_A at one thousand rpm for 5 s", [Stir(vessel="beaker_A", time_s=5.0, stir_speed_rpm=1000.0)]),
])
def test_slots_decide_what_the_sentence_shape_says(text: str, steps: list) -> None:
    assert P.generate(text, INV) == steps


def test_normalise_folds_unit_spellings() -> None:
    assert normalise("at 55 degrees C and 12 degC, 300 revs per minute, 5 degrees") == \
        "at 55 °c and 12 °c, 300 rpm, 5 °c"
    assert normalise("for 2 minutes and 5 seconds") == "for 125 s"
    assert normalise("give the beaker a stir") == "give the beaker a stir"  # not beaker_A
    assert normalise("Tube A should receive it") == "tube_A should receive it"


def test_split_drops_connectives_and_keeps_order_markers() -> None:
    cs = split_clauses(normalise("Before spinning it, add 5 mL water to beaker_A. Following that, go ahead"))
    assert [(c.text, c.order) for c in cs] == [("spinning it", "before"), ("add 5 ml water to beaker_A", "")]


@pytest.mark.parametrize(("text", "message"), [
    # a clause that is only an object and an unknown verb is refused, not dropped and not guessed at
    ("stir beaker_A for 20 s, then sluice it", "cannot tell which operation 'sluice it' asks for"),
    # the next clause does not complete a slot when it names another object or another operator
    ("heat flask_B to 40 C and stir tube_A for 5 s", "'heat flask_B to 40 c': HeatChill needs a time, none is given"),
    ("before stirring it for 5 s, wait", "cannot tell what 'it' refers to: no object is named in the instruction"),
    ("move box_A to square 14", "there is no grid cell G14: cells are G1..G12"),
])
def test_what_cannot_be_read_is_refused_by_name(text: str, message: str) -> None:
    with pytest.raises(GenerationError) as e:
        P.generate(text, INV)
    assert e.value.message == message
