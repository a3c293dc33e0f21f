"""The tagger backend: the assembly of labelled words into steps (no model: the labels are written here), the
grounding of each span's value, the refusal below the confidence threshold, the hybrid's hand-over, the
training generator, and (with trained weights only) the model itself."""

from __future__ import annotations

import pytest

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Stir, Transfer
from services.llm.backend import AmbiguousObject, GenerationError, MissingValue, NotUnderstood
from services.llm.grounding import object_id, place, quantity, reagent
from services.llm.tagger import DEFAULT_MODEL_DIR, HybridBackend, TaggerBackend, Unsure
from services.llm.tagging import LABELS, assemble, spans, words

INV = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=10.0, reagent="water"),
       InventoryItem(id="flask_B", kind="flask"), InventoryItem(id="vial_C", kind="vial"),
       InventoryItem(id="vial_D", kind="vial"), InventoryItem(id="box_A", kind="box"))


def tagged(pairs: str) -> tuple[str, list[str]]:
    """``"add/B-ADD 5/B-VOL mL/I-VOL"`` -> the text and its labels (a word without ``/`` is O)."""
    ws, labels = [], []
    for item in pairs.split():
        w, _, lab = item.partition("/")
        ws.append(w)
        labels.append(lab or "O")
    return " ".join(ws), labels


def run(pairs: str) -> list:
    text, labels = tagged(pairs)
    assert [w.text for w in words(text)] == text.split()
    return assemble(words(text), labels, INV, text)


def test_two_clauses_with_a_pronoun_and_the_default_stir_speed() -> None:
    assert run("add/B-ADD 5/B-VOL mL/I-VOL of water/B-REAGENT to beaker_A/B-TGT then/B-SEP stir/B-STIR it/B-TGT "
               "for 10/B-TIME s/I-TIME") == [Add(vessel="beaker_A", reagent="water", volume_ml=5.0),
                                             Stir(vessel="beaker_A", time_s=10.0, stir_speed_rpm=250.0)]


def test_a_transfer_names_its_source_and_its_target_in_either_order() -> None:
    assert run("pour/B-TRANSFER 2.5/B-VOL ml/I-VOL into/O flask_B/B-TGT from beaker/B-SRC A/I-SRC") == [
        Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=2.5)]


def test_noise_words_make_no_step() -> None:
    # a negated action is tagged O throughout: it is not a step
    assert run("don't stir flask_B ; please/O clean/B-CLEAN flask_B/B-TGT with ethanol/B-REAGENT thanks") == [
        CleanVessel(vessel="flask_B", solvent="ethanol")]


def test_repeat_copies_the_previous_step_with_a_new_object() -> None:
    assert run("heat/B-HEAT beaker_A/B-TGT to 50/B-TEMP °/I-TEMP C/I-TEMP for two/B-TIME minutes/I-TIME ,/B-SEP "
               "repeat/B-REPEAT for/I-REPEAT flask_B/B-TGT") == [
        HeatChill(vessel="beaker_A", temp_c=50.0, time_s=120.0), HeatChill(vessel="flask_B", temp_c=50.0, time_s=120.0)]


def test_a_gapped_clause_keeps_the_operator_and_the_other_slots() -> None:
    assert run("add/B-ADD 5/B-VOL mL/I-VOL of water/B-REAGENT to beaker_A/B-TGT and/B-SEP 3/B-VOL mL/I-VOL "
               "to flask_B/B-TGT") == [Add(vessel="beaker_A", reagent="water", volume_ml=5.0),
                                        Add(vessel="flask_B", reagent="water", volume_ml=3.0)]


def test_order_words_put_the_steps_in_the_order_they_happen() -> None:
    stir = Stir(vessel="flask_B", time_s=20.0)
    move = Move(object="flask_B", place="stirrer")
    assert run("stir/B-STIR flask_B/B-TGT for 20/B-TIME s/I-TIME after/B-EARLIER moving/B-MOVE it/B-TGT "
               "to the stirrer/B-PLACE") == [Move(object="flask_B", place="stirrer"), Stir(vessel="flask_B", time_s=20.0)]
    assert run("before/B-LATER stirring/B-STIR flask_B/B-TGT for 20/B-TIME s/I-TIME ,/B-SEP move/B-MOVE "
               "flask_B/B-TGT to the/B-PLACE stirrer/I-PLACE") == [move, stir]


def test_the_slots_decide_the_operator_where_the_operator_word_does_not_fit_them() -> None:
    assert run("heat/B-HEAT beaker_A/B-TGT to 40/B-TEMP C/I-TEMP for 1/B-TIME s/I-TIME ,/B-SEP whisk/B-HEAT it/B-TGT "
               "at 300/B-SPEED RPM/I-SPEED for 9/B-TIME s/I-TIME") == [
        HeatChill(vessel="beaker_A", temp_c=40.0, time_s=1.0), Stir(vessel="beaker_A", time_s=9.0, stir_speed_rpm=300.0)]
    # no operator word at all: a complete set of one operator's slots
    assert run("box_A/B-TGT belongs/O in cell/B-PLACE two/I-PLACE") == [Move(object="box_A", place="G2")]
    # but a bare object is no cleaning, and a clause the previous operator takes is a gapped one
    assert run("heat/B-HEAT beaker_A/B-TGT to 40/B-TEMP C/I-TEMP for 1/B-TIME s/I-TIME and/B-SEP flask_B/B-TGT "
               "for 20/B-TIME s/I-TIME") == [HeatChill(vessel="beaker_A", temp_c=40.0, time_s=1.0),
                                             HeatChill(vessel="flask_B", temp_c=40.0, time_s=20.0)]
    assert run("cool/B-HEAT down/B-HEAT flask_B/B-TGT to 4/B-TEMP C/I-TEMP for 1/B-TIME s/I-TIME") == [
        HeatChill(vessel="flask_B", temp_c=4.0, time_s=1.0)]


def test_a_missing_value_is_refused_with_its_field() -> None:
    with pytest.raises(MissingValue) as e:
        run("stir/B-STIR beaker_A/B-TGT")
    assert (e.value.operator, e.value.field) == ("Stir", "time_s")


@pytest.mark.parametrize("pairs, match", [
    ("stir/B-STIR beaker_A/B-TGT for 5/B-TIME s/I-TIME and 8/B-TIME s/I-TIME", "two time slots"),
    ("stir/B-STIR beaker_A/B-TGT at 40/B-TEMP C/I-TEMP to G4/B-PLACE", "no place in a Stir step"),
    ("paint/O beaker_A/B-TGT", "no operation"),
    ("beaker_A/B-TGT for 5/B-TIME s/I-TIME at G4/B-PLACE", "no operation"),
    ("repeat/B-REPEAT for flask_B/B-TGT", "nothing before it"),
    ("stir/B-STIR beaker_A/B-TGT for 5/B-TIME parsecs/I-TIME", "no unit of time"),
    ("move/B-MOVE it/B-TGT to G4/B-PLACE", "refers to nothing"),
])
def test_a_reading_the_spans_do_not_support_is_refused(pairs: str, match: str) -> None:
    with pytest.raises(NotUnderstood, match=match):
        run(pairs)


def test_an_object_outside_the_inventory_or_an_ambiguous_one_is_refused() -> None:
    with pytest.raises(GenerationError, match="tube_A is not in the inventory") as e:
        run("clean/B-CLEAN tube_A/B-TGT")
    assert e.value.code == "unknown_object"
    with pytest.raises(AmbiguousObject) as amb:
        run("clean/B-CLEAN the/B-TGT vial/I-TGT")
    assert amb.value.candidates == ("vial_C", "vial_D")


def test_spans_read_bio_labels() -> None:
    text, labels = tagged("add/B-ADD 5/B-VOL mL/I-VOL water/B-REAGENT")
    assert [(s.kind, s.text) for s in spans(words(text), labels, text)] == [
        ("ADD", "add"), ("VOL", "5 mL"), ("REAGENT", "water")]
    with pytest.raises(ValueError, match="unknown label 'B-FOO'"):
        spans(words("add x"), ["B-ADD", "B-FOO"])
    assert len(set(LABELS)) == len(LABELS) == 37


@pytest.mark.parametrize("text, kind, value", [
    ("twelve point five millilitres", "volume", 12.5), ("0.5 L", "volume", 500.0), ("250 uL", "volume", 0.25),
    ("10 mililitres", "volume", 10.0), ("12,5 ml", "volume", 12.5), ("half a minute", "time", 30.0),
    ("two and a half minutes", "time", 150.0), ("20 sec.", "time", 20.0), ("1.5 min", "time", 90.0),
    ("300 revs per minute", "speed", 300.0), ("-5 °C", "temp", -5.0), ("minus five degrees", "temp", -5.0),
    ("310.15 K", "temp", 37.0), ("fifteen°C", "temp", 15.0),
])
def test_quantities_are_read_from_their_span(text: str, kind: str, value: float) -> None:
    assert quantity(text, kind) == pytest.approx(value)  # type: ignore[arg-type]


def test_a_quantity_of_the_wrong_kind_or_without_a_number_is_refused() -> None:
    with pytest.raises(NotUnderstood, match="not a unit of time"):
        quantity("5 mL", "time")
    with pytest.raises(NotUnderstood, match="no number"):
        quantity("some water", "volume")


def test_objects_places_and_reagents_are_matched_with_typos_but_never_guessed() -> None:
    assert object_id("the Beakr-A", INV, None) == "beaker_A"
    assert object_id("the same flask", INV, "flask_B") == "flask_B"
    assert object_id("the flask", INV, None) == "flask_B"
    with pytest.raises(NotUnderstood, match="no kind of labware"):
        object_id("vessel zorbex_C", INV, "vial_C")  # never the focus in place of an unreadable id
    with pytest.raises(NotUnderstood, match="not the vial_C"):
        object_id("the same flask", INV, "vial_C")
    assert [place(t) for t in ("G4", "grid cell four", "position #9", "the stir plate", "the balance",
                               "the back left corner")] == ["G4", "G4", "G9", "stirrer", "scale", "G9"]
    with pytest.raises(NotUnderstood, match="no grid cell G14"):
        place("cell 14")
    assert [reagent(t) for t in ("EtOH", "deionised water", "ethnol", "sat. NaCl")] == [
        "ethanol", "water", "ethanol", "brine"]
    with pytest.raises(NotUnderstood, match="not a reagent"):
        reagent("the blue stuff")


def fixed(labels: list[str], conf: float):
    def predict(ws: list[str]) -> tuple[list[str], list[float]]:
        assert len(ws) == len(labels)
        return labels, [conf] * len(ws)
    return predict


def test_the_backend_answers_above_the_threshold_and_refuses_below() -> None:
    text, labels = tagged("move/B-MOVE box_A/B-TGT to G4/B-PLACE")
    assert TaggerBackend(fixed(labels, 0.99), min_confidence=0.9).generate(text, INV) == [
        Move(object="box_A", place="G4")]
    with pytest.raises(Unsure, match="not sure how to read") as e:
        TaggerBackend(fixed(labels, 0.6), min_confidence=0.9).generate(text, INV)
    assert e.value.words == ("move", "box_A", "to", "G4")
    with pytest.raises(NotUnderstood, match="empty"):
        TaggerBackend(fixed([], 1.0)).generate("  ", INV)


class _Parser:
    name = "parser"

    def generate(self, text, inventory, feedback=()):
        return [CleanVessel(vessel="beaker_A")]


def test_the_hybrid_hands_a_refused_wording_to_the_parser_and_keeps_a_refused_world() -> None:
    text, labels = tagged("move/B-MOVE box_A/B-TGT to G4/B-PLACE")
    hy = HybridBackend(TaggerBackend(fixed(labels, 0.5)), _Parser(), name="tagger+parser")
    assert hy.generate(text, INV) == [CleanVessel(vessel="beaker_A")] and hy.last_source == "parser"
    text, labels = tagged("move/B-MOVE box_C/B-TGT to G4/B-PLACE")
    hy = HybridBackend(TaggerBackend(fixed(labels, 0.99)), _Parser(), name="tagger+parser")
    with pytest.raises(GenerationError, match="box_C is not in the inventory"):
        hy.generate(text, INV)
    assert hy.last_source == "tagger"


def test_the_generator_is_seeded_its_labels_assemble_and_it_keeps_the_eval_verbs_out() -> None:
    from bench.llm_data.templates import HELDOUT_LEXICON, NOVEL_LEXICON
    from training.tagger_data import VERBS, make_samples

    a, dropped = make_samples(3, 60)
    assert [s.text for s in a] == [s.text for s in make_samples(3, 60)[0]]
    assert dropped < 15
    for s in a:
        assert assemble(words(s.text), s.labels, s.inventory, s.text) == list(s.steps)
    eval_verbs = {v for lex in (HELDOUT_LEXICON, NOVEL_LEXICON) for vs in lex.values() for pair in vs for v in pair}
    ours = {w for vs in VERBS.values() for triple in vs for v in triple for w in v.split()}
    assert not ours & eval_verbs


@pytest.fixture(scope="module")
def trained() -> TaggerBackend:
    if not (DEFAULT_MODEL_DIR / "tagger.json").is_file():
        pytest.skip(f"no trained tagger in {DEFAULT_MODEL_DIR}: make it with "
                    f"`nice -n 15 python -m training.tagger` (about 12 min on one CPU thread)")
    from services.llm.tagger import tagger_backend

    return tagger_backend(str(DEFAULT_MODEL_DIR))


def test_the_trained_tagger_reads_plain_instructions(trained: TaggerBackend) -> None:
    assert trained.generate("Add 5 mL of water to beaker_A, then stir it for 10 s", INV) == [
        Add(vessel="beaker_A", reagent="water", volume_ml=5.0), Stir(vessel="beaker_A", time_s=10.0)]
    assert trained.generate("please move box_A to G7", INV) == [Move(object="box_A", place="G7")]
    with pytest.raises(NotUnderstood):
        trained.generate("paint beaker_A", INV)


def test_a_clause_without_an_object_is_not_a_gapped_repetition() -> None:
    with pytest.raises(NotUnderstood, match="no operation"):
        run("move/B-MOVE box_A/B-TGT to row/B-PLACE 1/I-PLACE ,/B-SEP column/B-PLACE 2/I-PLACE")


class _Refuses:
    name = "parser"

    def generate(self, text, inventory, feedback=()):
        raise NotUnderstood("no verb")


def test_the_checked_backend_refuses_where_the_tagger_is_sure_of_another_protocol() -> None:
    from services.llm.tagger import CheckedBackend

    text, labels = tagged("clean/B-CLEAN beaker_A/B-TGT")
    agree = CheckedBackend(_Parser(), TaggerBackend(fixed(labels, 0.99)), name="minilm+tagger")
    assert agree.generate(text, INV) == [CleanVessel(vessel="beaker_A")] and agree.last_source == "parser"
    text, labels = tagged("move/B-MOVE box_A/B-TGT to G4/B-PLACE")
    other = CheckedBackend(_Parser(), TaggerBackend(fixed(labels, 0.99)), name="minilm+tagger")
    with pytest.raises(NotUnderstood, match="read the instruction differently"):
        other.generate(text, INV)
    # an unsure tagger does not veto, and a parser refusal is answered by a sure tagger only
    assert CheckedBackend(_Parser(), TaggerBackend(fixed(labels, 0.5)), name="m").generate(text, INV) == [
        CleanVessel(vessel="beaker_A")]
    filled = CheckedBackend(_Refuses(), TaggerBackend(fixed(labels, 0.99)), name="m")
    assert filled.generate(text, INV) == [Move(object="box_A", place="G4")] and filled.last_source == "tagger"
    with pytest.raises(NotUnderstood, match="no verb"):
        CheckedBackend(_Refuses(), TaggerBackend(fixed(labels, 0.5)), name="m").generate(text, INV)
