"""The ``chatty`` development split: seeded, feasible, every object named, and the phrasings it promises occur."""

from __future__ import annotations

import random
import re

from bench.llm_data.chatty import chatty_pairs, duration, volume
from schemas.llm import HeatChill, Stir
from tests.llm.split_checks import assert_ids_named, assert_seeded_and_feasible


def test_chatty_split_is_seeded_and_feasible() -> None:
    assert_seeded_and_feasible(chatty_pairs, 0)


def test_every_object_is_named_by_its_id() -> None:
    assert_ids_named(chatty_pairs, "_ -")


def test_the_promised_phrasings_occur() -> None:
    texts = "\n\n".join(p.text for p in chatty_pairs(0, 300))
    for needle in ("I need ", "should end up with ", "basically ", "go ahead and ", "if you could", "(not ",
                   "rather than ", ", sorry, ", "no wait", "the former", "the latter", "that one", "the same vessel",
                   ", i.e. ", "favour", "favor", "milliliters", "millilitres", "deionised", "deionized", " - say "):
        assert needle in texts, needle


def test_times_are_stretched_but_bounded() -> None:
    times = [s.time_s for p in chatty_pairs(1, 300) for s in p.steps if isinstance(s, Stir | HeatChill)]
    assert any(t >= 60 and t % 60 for t in times) and any(t <= 30 for t in times)
    assert max(times) <= 900


def test_a_correction_ends_on_the_true_value() -> None:
    rng = random.Random(0)
    vols = [volume(6.0, rng) for _ in range(400)]
    fixes = [v for v in vols if "sorry" in v or "no" in v or "correction" in v]
    assert fixes and all(re.search(r"\b(?:6|six) (?:mL|ml|millilitres|milliliters|mls|cc)\)?$", v) for v in fixes), fixes
    assert all(re.search(r"\b(?:6|six) \w+$", v) for v in vols if v not in fixes)
    assert "90 seconds, i.e. a minute and a half" in {duration(90.0, rng) for _ in range(400)}
