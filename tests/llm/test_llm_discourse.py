"""The structured parser on discourse that is not one clause per step: reversed order ("..., but before
that, ..."), numbered lists, topics and grasps ("as for flask_B, shake it", "pick it up and set it down in
G4"), purpose clauses, coordinated verbs ("empty and rinse"), fronted times ("then for 20 s, stir ..."),
reagent synonyms, and a quantity the verb's operator has no use for. Written by hand, one mechanism per case."""

from __future__ import annotations

import pytest

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Stir, Transfer
from services.llm.backend import GenerationError
from services.llm.lexicon import canonical_reagent
from services.llm.nlnorm import normalise
from services.llm.parser import StructuredParser
from services.llm.slots import split_clauses

INV = tuple(InventoryItem(id=i, kind=i.split("_")[0], volume_ml=v) for i, v in
            [("beaker_A", 50.0), ("flask_B", 0.0), ("tube_A", 10.0), ("box_A", 0.0)])
P = StructuredParser()
ADD = Add(vessel="flask_B", reagent="water", volume_ml=5.0)


@pytest.mark.parametrize(("text", "steps"), [
    ("stir flask_B for 10 s, but before that, add 5 mL of water to it", [ADD, Stir(vessel="flask_B", time_s=10.0)]),
    ("move tube_A to cell 3, though first, stir it for 4 s",
     [Stir(vessel="tube_A", time_s=4.0), Move(object="tube_A", place="G3")]),
    ("clean tube_A. Then stir beaker_A for 3 s, but before that, move box_A to G2",
     [CleanVessel(vessel="tube_A"), Move(object="box_A", place="G2"), Stir(vessel="beaker_A", time_s=3.0)]),
    ("1) add 5 mL of water to flask_B; 2) stir flask_B for 12 s", [ADD, Stir(vessel="flask_B", time_s=12.0)]),
    ("Step 1: move box_A to cell 3. Step 2: clean tube_A", [Move(object="box_A", place="G3"),
                                                           CleanVessel(vessel="tube_A")]),
    ("add 5 mL of water to flask_B, then as for tube_A, stir it for 6 s", [ADD, Stir(vessel="tube_A", time_s=6.0)]),
    ("pick box_A up and set it down in slot G7", [Move(object="box_A", place="G7")]),
    ("to make room, move box_A to G9", [Move(object="box_A", place="G9")]),
    ("stir tube_A for 5 s so that the solid dissolves", [Stir(vessel="tube_A", time_s=5.0)]),
    ("have tube_A emptied and rinsed with EtOH", [CleanVessel(vessel="tube_A", solvent="ethanol")]),
    ("empty and rinse tube_A", [CleanVessel(vessel="tube_A")]),
    ("empty 3 mL from beaker_A into flask_B", [Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=3.0)]),
    ("take 3 mL out of beaker_A and add it to flask_B",
     [Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=3.0)]),
    ("heat beaker_A to 40 °C for 5 s. Then for 20 s, stir it", [HeatChill(vessel="beaker_A", temp_c=40.0, time_s=5.0),
                                                               Stir(vessel="beaker_A", time_s=20.0)]),
    ("add 5 mL of deionised water to flask_B, thanks", [ADD]),
    ("I'd like you to pick box_A up and set it down on the balance", [Move(object="box_A", place="scale")]),
])
def test_discourse_shapes(text: str, steps: list) -> None:
    assert P.generate(text, INV) == steps


def test_reagent_names_are_canonical() -> None:
    assert canonical_reagent(["deionised", "water"]) == "water"
    assert canonical_reagent(["buffer", "solution"]) == "buffer"
    assert canonical_reagent(["etoh"]) == "ethanol" and canonical_reagent(["phme"]) == "toluene"
    assert canonical_reagent(["saturated"]) is None


def test_list_markers_are_not_numbers_of_the_step() -> None:
    cs = split_clauses(normalise("1. move box_A to cell 3. 2. add 5 mL of water to flask_B"))
    assert [c.text for c in cs] == ["move box_A to cell 3", "add 5 ml of water to flask_B"]


def test_a_grasp_alone_is_refused() -> None:
    with pytest.raises(GenerationError) as e:
        P.generate("pick box_A up", INV)
    assert e.value.message == "cannot tell which operation 'pick box_A up' asks for"
