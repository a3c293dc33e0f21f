"""The ``sop`` development split: seeded, feasible, every object named, and the phrasings it promises occur."""

from __future__ import annotations

import random
import re

from bench.llm_data.sop import clock, duration, kelvin, min_sec, sop_pairs, temperature, volume
from schemas.llm import HeatChill, Stir
from tests.llm.split_checks import assert_ids_named, assert_seeded_and_feasible


def test_sop_split_is_seeded_and_feasible() -> None:
    assert_seeded_and_feasible(sop_pairs, 0)


def test_every_object_is_named_by_its_id() -> None:
    assert_ids_named(sop_pairs, "_ -")


def test_the_promised_phrasings_occur() -> None:
    texts = "\n\n".join(p.text for p in sop_pairs(0, 300))
    for needle in ("1) ", "(i) ", "(ii) ", "a. ", "Step 2 - ", "; ", "Could you ", "Would you mind ", "?",
                   "afterwards", "inally", "beforehand", "prior to ", "Addition of ", "mls", "millilitres", " L ",
                   "e1 mL", "min 30 s", "00:0", " sec", "degC", " K ", " oC", "rev min-1", "min^-1", "receiver ",
                   "source ", "the weighing station", "cell #", "EtOH", "(gloves on)", "vortex", "aspirate"):
        assert needle in texts, needle
    assert re.search(r"\b\d+(?:\.\d)?ml\b", texts)
    assert re.search(r"\b(?:ten|twelve|fifteen|twenty) millilitres\b", texts)
    assert not re.search(r"\bthen\b", texts, re.IGNORECASE)


def test_times_are_stretched_but_bounded() -> None:
    pairs = sop_pairs(1, 300)
    times = [s.time_s for p in pairs for s in p.steps if isinstance(s, Stir | HeatChill)]
    assert any(t >= 60 and t % 60 for t in times) and any(t <= 30 for t in times)
    assert max(times) <= 900


def test_unit_spellings_are_exact() -> None:
    assert clock(150.0) == "00:02:30" and clock(900.0) == "00:15:00"
    assert [min_sec(150.0, k) for k in range(3)] == ["2 min 30 s", "2m30s", "2 min 30 sec"]
    assert min_sec(120.0, 0) == "2 min"
    assert kelvin(60.0) == "333.15 K" and kelvin(0.0) == "273.15 K"
    rng = random.Random(0)
    vols = {volume(10.0, rng) for _ in range(400)}
    assert {"10ml", "10 mls", "ten millilitres", "0.01 L", "1e1 mL", "10.0 mL"} <= vols
    assert all(re.match(r"(?:10(?:\.0)?|0\.01|1[eE]1|ten)(?![\d.])", v) for v in vols), vols
    durs = {duration(150.0, rng) for _ in range(400)}
    assert {"2 min 30 s", "150 sec", "00:02:30", "2.5 min", "two and a half minutes"} <= durs
    temps = {temperature(60.0, rng) for _ in range(400)}
    assert {"60 degC", "333.15 K", "60 oC"} <= temps
