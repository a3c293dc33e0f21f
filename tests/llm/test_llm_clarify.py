"""A question instead of a bare refusal (services/llm/clarify.py): an ambiguous object, a missing value
and an unknown verb each get a typed Clarification; every reading offered is a whole, validated protocol
whose values and objects are written in the instruction."""

from __future__ import annotations

import re

import pytest

from schemas.llm import CleanVessel, GenerateReply, InventoryItem, Reading, Stir, Transfer
from services.llm.clarify import nearest_operators
from services.llm.generator import Generator, GeneratorConfig
from services.llm.xdl import render

INV = (InventoryItem(id="vial_A", kind="vial", volume_ml=10.0, reagent="water"), InventoryItem(id="vial_C", kind="vial"),
       InventoryItem(id="beaker_A", kind="beaker", volume_ml=20.0, reagent="water"),
       InventoryItem(id="flask_B", kind="flask"), InventoryItem(id="flask_C", kind="flask"))


@pytest.fixture(scope="module")
def gen() -> Generator:
    return Generator(GeneratorConfig(backend="parser"))


def refused(gen: Generator, text: str) -> GenerateReply:
    rep = gen.generate(text, INV)
    assert rep.protocol is None and rep.error is not None and rep.clarification is not None, rep
    return rep


def assert_grounded(text: str, r: Reading) -> None:
    """Every number of the reading's protocol is written in the instruction, and its XDL is its steps'."""
    written = {float(x) for x in re.findall(r"\d+(?:\.\d+)?", text)}
    for s in r.steps:
        for name in ("volume_ml", "time_s", "temp_c"):
            if hasattr(s, name):
                assert getattr(s, name) in written, (name, s, text)
        if isinstance(s, Stir) and s.stir_speed_rpm != 250.0:
            assert s.stir_speed_rpm in written
    assert r.xdl == render(r.steps, INV)


def test_an_ambiguous_object_offers_the_readings_that_validate(gen: Generator) -> None:
    text = "Transfer 4 mL from the vial to vial_C"
    rep = refused(gen, text)
    c = rep.clarification
    assert c is not None and (c.kind, c.words) == ("ambiguous_object", "the vial")
    # vial_C -> vial_C is no transfer: the one reading left is vial_A's
    assert [r.text for r in c.candidates] == ["Transfer 4 mL from vial_A to vial_C"]
    assert c.candidates[0].steps == (Transfer(from_vessel="vial_A", to_vessel="vial_C", volume_ml=4.0),)
    assert c.question == "'the vial' could be vial_A or vial_C; did you mean: Transfer 4 mL from vial_A to vial_C?"
    assert rep.error is not None and rep.error.code == "invalid_request" and "ambiguous" in rep.error.message
    assert_grounded(text, c.candidates[0])


def test_each_reading_is_the_whole_protocol(gen: Generator) -> None:
    text = "pour 5 mL from beaker_A into the flask, then stir it for 10 s"
    c = refused(gen, text).clarification
    assert c is not None and c.kind == "ambiguous_object"
    assert [r.steps for r in c.candidates] == [
        (Transfer(from_vessel="beaker_A", to_vessel=f, volume_ml=5.0), Stir(vessel=f, time_s=10.0))
        for f in ("flask_B", "flask_C")]
    assert c.candidates[1].text == "Transfer 5 mL from beaker_A to flask_C, then Stir flask_C for 10 s"
    for r in c.candidates:
        assert_grounded(text, r)


def test_an_ambiguous_object_with_no_valid_reading_asks_which(gen: Generator) -> None:
    c = refused(gen, "stir the flask for 10 s").clarification  # both flasks are empty: neither stirs
    assert c is not None and c.kind == "ambiguous_object" and c.candidates == ()
    assert c.question == "'the flask' could be flask_B or flask_C: which one?"


@pytest.mark.parametrize(("text", "operator", "field", "question"), [
    ("transfer from vial_A to vial_C", "Transfer", "volume_ml",
     "Transfer from vial_A to vial_C: how many mL? The instruction gives no volume."),
    ("add water to vial_C", "Add", "volume_ml", "Add to vial_C: how many mL? The instruction gives no volume."),
    ("stir vial_A", "Stir", "time_s", "Stir vial_A: for how long? The instruction gives no time."),
    ("heat vial_A to 40 °C", "HeatChill", "time_s", "Hold vial_A at 40 °C: for how long? The instruction gives no time."),
    ("move vial_A", "Move", "place",
     "Move vial_A: to which place (G1..G12, stirrer or scale)? The instruction gives no place."),
])
def test_a_missing_value_is_asked_for_and_never_made_up(gen: Generator, text: str, operator: str, field: str,
                                                         question: str) -> None:
    c = refused(gen, text).clarification
    assert c is not None and (c.kind, c.operator, c.field, c.question) == ("missing_value", operator, field, question)
    assert c.candidates == ()


def test_an_unknown_verb_offers_the_nearest_operators(gen: Generator) -> None:
    c = refused(gen, "claen vial_A with ethanol").clarification
    assert c is not None and c.kind == "unknown_verb" and c.words == "claen vial_A with ethanol"
    assert [r.steps for r in c.candidates] == [(CleanVessel(vessel="vial_A", solvent="ethanol"),)]
    assert c.question == "'claen' is not a known operation; did you mean: Clean vial_A with ethanol?"
    # a reading the verb names but the instruction gives no value for: offered, with the value asked for
    c2 = refused(gen, "mvoe vial_A").clarification
    assert c2 is not None and [(r.text, r.steps, r.missing) for r in c2.candidates] == [("Move vial_A", (), ("place",))]
    assert c2.question.endswith("did you mean: Move vial_A (to which place (G1..G12, stirrer or scale)?)?")
    # nothing near: the question lists the operations instead of guessing
    c3 = refused(gen, "paint vial_A").clarification
    assert c3 is not None and c3.candidates == ()
    assert c3.question == ("'paint' is not a known operation: say which of Add, Transfer, Stir, HeatChill, "
                           "CleanVessel, Move to do.")


@pytest.mark.parametrize(("verb", "ops"), [("claen", ["CleanVessel"]), ("stri", ["Stir"]), ("mvoe", ["Move"]),
                                           ("heta", ["HeatChill"]), ("paint", []), ("trasnfer", ["Transfer"])])
def test_nearest_operators_by_edit_similarity(verb: str, ops: list[str]) -> None:
    assert nearest_operators(verb) == ops


def test_a_clear_instruction_gets_no_question(gen: Generator) -> None:
    rep = gen.generate("transfer 4 mL from vial_A to vial_C", INV)
    assert rep.protocol is not None and rep.clarification is None
    assert rep.protocol.summary == "Transfer 4 mL from vial_A to vial_C"
    absent = gen.generate("stir tube_C for 20 s", INV)  # an object that is not there: a plain refusal
    assert absent.error is not None and absent.error.code == "unknown_object" and absent.clarification is None
