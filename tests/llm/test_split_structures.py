"""The ``structures`` development split: seeded, feasible, every object named, the promised structures occur, and its
spellings of a value are exact."""

from __future__ import annotations

import random
import re

from bench.llm_data.structure_words import duration, place, seconds_adj, volume
from bench.llm_data.structures import structures_pairs
from schemas.llm import HeatChill, Stir
from tests.llm.split_checks import assert_ids_named, assert_seeded_and_feasible


def test_structures_split_is_seeded_and_feasible() -> None:
    assert_seeded_and_feasible(structures_pairs, 0)


def test_every_object_is_named_by_its_id() -> None:
    assert_ids_named(structures_pairs, "_ ")


def test_the_promised_structures_occur() -> None:
    texts = "\n\n".join(p.text for p in structures_pairs(0, 400))
    for needle in ("Having ", ", but only after ", " has been ", "As soon as ", " first)", ", and only then ", " → ",
                   " was added ", " mmol)", "respectively", " twice", "Run ", "(a) ", "[2] ",
                   "T (°C)", "vol (mL)", "(mm:ss)", "′", "1/min", "row ", "-second stir", "aliquot",
                   " bath for ", "-rinse ", "the receiving ", "the mixture", "(pH 7", " and then "):
        assert needle in texts, needle
    assert re.search(r"\b\d+,\d ?m", texts)  # a decimal comma
    heading = r"\w+[_ ][A-D][:,] (?:add|pour in|stir|rinse|clean|keep|hold|bring|heat|warm|cool) "
    assert re.search(heading, texts)  # one vessel heading two steps
    assert re.search(r"\b[Tt]o \w+[_ ][A-D] was added ", texts)  # the inversion of experimental sections


def test_times_are_stretched_but_bounded() -> None:
    times = [s.time_s for p in structures_pairs(1, 300) for s in p.steps if isinstance(s, Stir | HeatChill)]
    assert any(t >= 60 and t % 60 for t in times) and any(t <= 30 for t in times)
    assert max(times) <= 900


def _seconds(text: str) -> float:
    """An independent reading of this split's duration spellings, for the exactness test below."""
    if m := re.fullmatch(r"(\d+):(\d\d) min|(\d\d):(\d\d) \(mm:ss\)|(\d+)['′](\d\d)[\"″]", text):
        a, b = [int(g) for g in m.groups() if g is not None]
        return 60.0 * a + b
    if m := re.fullmatch(r"(\d+) min\.? (\d+) s(?:ec\.)?", text):
        return 60.0 * int(m[1]) + int(m[2])
    if m := re.fullmatch(r"(\d+(?:,5)?) min(?:\.|utes)?", text):
        return 60.0 * float(m[1].replace(",", "."))
    m = re.fullmatch(r"(\d+) ?(?:s|sec\.|secs\.|seconds|sec)", text)
    assert m, text
    return float(m[1])


def test_spellings_are_exact() -> None:
    rng = random.Random(0)
    for t in (5.0, 20.0, 60.0, 90.0, 150.0, 900.0):
        for _ in range(60):
            assert _seconds(duration(t, rng, euro=True)) == t
    assert {duration(90.0, rng) for _ in range(300)} >= {"1:30 min", "01:30 (mm:ss)", "1′30″", "1 min. 30 sec."}
    assert "1,5 min" in {duration(90.0, rng, euro=True) for _ in range(300)}
    assert {volume(7.5, rng, euro=True) for _ in range(100)} <= {"7,5 mL", "7,5 ml", "7,5mL", "7,5 ml.", "7,5ml"}
    assert "7½ mL" in {volume(7.5, rng) for _ in range(300)}
    assert seconds_adj(20.0) == "20-second" and seconds_adj(120.0) == "2-minute" and seconds_adj(90.0) == "90-second"
    assert "row 2, column 3" in {place("G7", rng) for _ in range(300)}  # row 1 nearest the arm, column 1 on its left
    assert "G-12" in {place("G12", rng) for _ in range(300)}
