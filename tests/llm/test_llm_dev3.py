"""The ``dev3`` development split: seeded, feasible, every object named, and the phrasings it promises occur."""

from __future__ import annotations

import re
from collections.abc import Sequence

from schemas.llm import HeatChill, Step, Stir
from services.llm.dev3 import dev3_pairs, duration, words
from services.llm.units import parse_quantity
from services.llm.validator import Validator


def _ids(steps: tuple[Step, ...]) -> set[str]:
    out: set[str] = set()
    for s in steps:
        for a in ("vessel", "from_vessel", "to_vessel", "object"):
            if isinstance(getattr(s, a, None), str):
                out.add(getattr(s, a))
    return out


def test_dev3_is_seeded_and_feasible() -> None:
    a, b = dev3_pairs(0, 60), dev3_pairs(0, 60)
    assert [(p.text, p.steps) for p in a] == [(p.text, p.steps) for p in b]
    assert [p.text for p in a] != [p.text for p in dev3_pairs(1, 60)]
    v = Validator()
    assert all(v.validate_steps(p.steps, p.inventory).ok for p in a)
    assert [len(p.steps) for p in dev3_pairs(0, 300)].count(2) > 80  # the 30/40/30 mix of datasets._steps


def test_every_object_is_named_by_its_id() -> None:
    for p in dev3_pairs(0, 300):
        for oid in _ids(p.steps):
            kind, letter = oid.rsplit("_", 1)
            assert re.search(rf"\b{kind}[_ -]{letter}\b", p.text, re.IGNORECASE), (oid, p.text)


def test_the_promised_phrasings_occur() -> None:
    texts = "\n\n".join(p.text for p in dev3_pairs(0, 300))
    for needle in ("but before that", "\n", "Step 2: ", "µL", "millilitres", "cc ", "EtOH", "the balance",
                   "slot G", "swill", "homogenis", "rev/min", "℃", " K ", "degrees", "(it is the one with the blue tag)",
                   " is to be ", "-> ", "once you have", "before ", "it up"):
        assert needle in texts, needle
    assert re.search(r"\bcell (?:one|two|three|four|six|seven|nine|ten|eleven|twelve)\b", texts)
    assert re.search(r"\b(?:twenty|thirty|fifteen|seven and a half)\b", texts)
    assert not re.search(r"\b(?:up|out) it\b", texts)


def test_times_reach_minutes_and_are_written_exactly() -> None:
    pairs = dev3_pairs(0, 300)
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
