"""The ``notebook`` development split: seeded, feasible, every object named, and the phrasings it promises occur."""

from __future__ import annotations

import re
from collections.abc import Sequence

from bench.llm_data.notebook import duration, notebook_pairs
from bench.llm_data.notebook import spelled_out as words
from schemas.llm import HeatChill, Stir
from services.llm.units import parse_quantity
from tests.llm.split_checks import assert_ids_named, assert_seeded_and_feasible


def test_notebook_split_is_seeded_and_feasible() -> None:
    assert_seeded_and_feasible(notebook_pairs, 0)


def test_every_object_is_named_by_its_id() -> None:
    assert_ids_named(notebook_pairs, "_ -")


def test_the_promised_phrasings_occur() -> None:
    texts = "\n\n".join(p.text for p in notebook_pairs(0, 300))
    for needle in ("but before that", "\n", "Step 2: ", "µL", "millilitres", "cc ", "EtOH", "the balance",
                   "slot G", "swill", "homogenis", "rev/min", "℃", " K ", "degrees", "(it is the one with the blue tag)",
                   " is to be ", "-> ", "once you have", "before ", "it up"):
        assert needle in texts, needle
    assert re.search(r"\bcell (?:one|two|three|four|six|seven|nine|ten|eleven|twelve)\b", texts)
    assert re.search(r"\b(?:twenty|thirty|fifteen|seven and a half)\b", texts)
    assert not re.search(r"\b(?:up|out) it\b", texts)


def test_times_reach_minutes_and_are_written_exactly() -> None:
    pairs = notebook_pairs(0, 300)
    times = [s.time_s for p in pairs for s in p.steps if isinstance(s, Stir | HeatChill)]
    assert any(t > 30 and t % 60 == 30 for t in times) and any(t >= 60 and t % 60 == 0 for t in times)
    assert max(times) <= 1800
    texts = " ".join(p.text for p in pairs)
    assert re.search(r"\d+(?:\.5)? min", texts) and re.search(r"\d+\.5 min|and a half minutes|minute and a half", texts)


class _Fixed:
    """A stand-in for random.Random that always picks option ``k`` (and never spells numbers out)."""

    def __init__(self, k: int) -> None:
        self.k = k

    def random(self) -> float:
        return 0.99

    def choice(self, seq: Sequence[str]) -> str:
        return seq[min(self.k, len(seq) - 1)]


def test_durations_mean_what_they_say() -> None:
    assert duration(90.0, _Fixed(2)) == "a minute and a half"  # type: ignore[arg-type]
    assert duration(90.0, _Fixed(3)) == "1 min 30 s"  # type: ignore[arg-type]
    assert parse_quantity(duration(90.0, _Fixed(1)), "time") == 90.0  # type: ignore[arg-type]
    assert parse_quantity(duration(1800.0, _Fixed(1)), "time") == 1800.0  # type: ignore[arg-type]
    assert duration(1800.0, _Fixed(2)) == "half an hour"  # type: ignore[arg-type]


def test_number_words() -> None:
    assert [words(n) for n in (0, 7, 13, 40, 45, 300, 250)] == [
        "zero", "seven", "thirteen", "forty", "forty-five", "three hundred", "two hundred and fifty"]
