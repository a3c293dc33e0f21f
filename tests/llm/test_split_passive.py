"""The ``passive`` development split: seeded, feasible, every object named, and the phrasings it promises occur."""

from __future__ import annotations

import random
import re

from bench.llm_data.indirect import INDIRECT_VERBS
from bench.llm_data.passive import PASSIVE_VERBS, number_words, passive_pairs, passive_realise
from bench.llm_data.templates import HELDOUT_LEXICON, NOVEL_LEXICON, TRAIN_LEXICON
from schemas.llm import Add, CleanVessel, Move, Step, Stir, Transfer
from tests.llm.split_checks import assert_ids_named, assert_seeded_and_feasible


def test_passive_split_is_seeded_and_feasible() -> None:
    assert_seeded_and_feasible(passive_pairs, 2)


def test_every_object_is_named_by_its_id() -> None:
    assert_ids_named(passive_pairs, "_ ")


def test_the_promised_phrasings_occur() -> None:
    texts = " ".join(p.text for p in passive_pairs(0, 600))
    for needle in ("but before that", "1) ", "(2) ", "Step 1: ", " it ", "the same ", "is to be", "as for ",
                   "µL", " cc", "deg C", "degrees Celsius", "rev/min", "half a minute", " sec", "EtOH",
                   "the balance", "the stirrer plate", "cell 9", "slot G", "so that", "run the stirrer under"):
        assert needle in texts, needle
    assert re.search(r"\b(?:twenty|thirty|fifteen)\b", texts)


def test_pronouns_only_mean_the_object_of_the_clause_before() -> None:
    # Transfer then Stir of the target: "it" would be ambiguous after a two-vessel clause, so never "it" there
    steps: list[Step] = [Transfer(from_vessel="flask_B", to_vessel="beaker_A", volume_ml=5.0),
                         Stir(vessel="beaker_A", time_s=20.0)]
    texts = {passive_realise(steps, random.Random(k)) for k in range(60)}
    assert not any(re.search(r"\b(?:shake|blend|homogenise|rock) it\b", t) and "as for" not in t.lower() for t in texts)
    steps = [Add(vessel="beaker_A", reagent="water", volume_ml=5.0), CleanVessel(vessel="beaker_A")]
    texts = {passive_realise(steps, random.Random(k)) for k in range(60)}
    assert any(" it" in t for t in texts) and all("beaker" in t.lower() for t in texts)


def test_verbs_are_its_own() -> None:
    own = {v for vs in PASSIVE_VERBS.values() for pair in vs for v in pair}
    others = {w for lex in (TRAIN_LEXICON, HELDOUT_LEXICON, NOVEL_LEXICON, INDIRECT_VERBS) for vs in lex.values()
              for pair in vs for w in pair}
    assert not own & others
    assert all(len(vs) >= 4 for vs in PASSIVE_VERBS.values())


def test_number_words() -> None:
    assert [number_words(n) for n in (0, 7, 13, 40, 45, 300, 250)] == [
        "zero", "seven", "thirteen", "forty", "forty-five", "three hundred", "two hundred and fifty"]
    moved = {passive_realise([Move(object="box_A", place="G9")], random.Random(k)) for k in range(30)}
    assert all(re.search(r"\b(?:9|nine|G9)\b", t) for t in moved) and any("nine" in t for t in moved)
