"""The blind NL -> XDL test split: seeded, feasible ground truth, and every object named in its sentence."""

from __future__ import annotations

import re

from bench.llm_data.blind import blind_pairs
from schemas.llm import DEFAULT_STIR_SPEED_RPM, Add, Move, Step, Stir, Transfer
from services.llm.validator import Validator


def _ids(s: Step) -> list[str]:
    if isinstance(s, Transfer):
        return [s.from_vessel, s.to_vessel]
    return [s.object] if isinstance(s, Move) else [s.vessel]


def _names(text: str, oid: str) -> bool:
    """Whether ``text`` writes ``oid`` out, as ``flask_B`` or ``flask B`` (any case, whole word)."""
    kind, letter = oid.rsplit("_", 1)
    return re.search(rf"\b{re.escape(kind)}[_ ]{letter}\b", text, flags=re.IGNORECASE) is not None


def test_blind_split_is_deterministic_per_seed() -> None:
    a, b = blind_pairs(3, 40), blind_pairs(3, 40)
    assert a == b
    assert [p.text for p in a] != [p.text for p in blind_pairs(4, 40)]
    assert all(p.split == "blind" for p in a)


def test_blind_ground_truth_validates_against_its_inventory() -> None:
    val = Validator()
    pairs = blind_pairs(0, 200)
    assert len(pairs) == 200
    for p in pairs:
        res = val.validate_steps(p.steps, p.inventory)
        assert res.ok, (p.text, p.steps, res.issues)
    ops = {type(s) for p in pairs for s in p.steps}
    assert len(ops) == 6
    assert {len(p.steps) for p in pairs} == {1, 2, 3}


def test_every_sentence_names_each_object_of_its_steps() -> None:
    # the checker itself must be able to fail
    assert _names("decant 5 mL from beaker_A into flask B", "flask_B")
    assert not _names("decant 5 mL from beaker_A into it", "flask_B")
    assert not _names("flask_BC", "flask_B")
    for p in blind_pairs(1, 300):
        for s in p.steps:
            for oid in _ids(s):
                assert _names(p.text, oid), (oid, p.text)


_WORDS = ("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen sixteen "
          "seventeen eighteen nineteen twenty").split()


def _numbers(text: str) -> set[float]:
    """Every number written in ``text``: digits, and number words up to twenty (with "and a half")."""
    out = {float(x) for x in re.findall(r"\d+(?:\.\d+)?", text)}
    for m in re.finditer(rf"\b({'|'.join(_WORDS)})\b( and a half)?", text, flags=re.IGNORECASE):
        out.add(_WORDS.index(m.group(1).lower()) + (0.5 if m.group(2) else 0.0))
    return out


def test_blind_sentences_carry_the_volumes_and_speeds() -> None:
    """Each Add/Transfer volume (in mL or µL) and each non-default stir speed is written in the sentence."""
    assert _numbers("dispense seven and a half mL, then 1500 uL") == {7.5, 1500.0}
    for p in blind_pairs(2, 300):
        nums = _numbers(p.text)
        for s in p.steps:
            if isinstance(s, Add | Transfer):
                assert {s.volume_ml, s.volume_ml * 1000} & nums, (s, p.text)
            elif isinstance(s, Stir) and s.stir_speed_rpm != DEFAULT_STIR_SPEED_RPM:
                assert s.stir_speed_rpm in nums, (s, p.text)
