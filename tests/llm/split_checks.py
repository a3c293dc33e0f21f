"""Checks shared by the tests of the hand-written splits (passive, notebook, ...): seeded, feasible, every object named."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

from bench.llm_data.templates import XdlPair
from schemas.llm import Step
from services.llm.validator import Validator

Pairs = Callable[[int, int], Sequence[XdlPair]]


def step_ids(steps: tuple[Step, ...]) -> set[str]:
    """Every object id the steps name (vessels and moved objects)."""
    out: set[str] = set()
    for s in steps:
        for a in ("vessel", "from_vessel", "to_vessel", "object"):
            if isinstance(v := getattr(s, a, None), str):
                out.add(v)
    return out


def assert_seeded_and_feasible(pairs: Pairs, seed: int) -> None:
    """The same seed gives the same pairs, another seed others; every protocol validates; the
    step-count mix of ``templates`` holds (about 40 % two-step protocols)."""
    a, b = pairs(seed, 50), pairs(seed, 50)
    assert [(p.text, p.steps) for p in a] == [(p.text, p.steps) for p in b]
    assert [p.text for p in a] != [p.text for p in pairs(seed + 1, 50)]
    v = Validator()
    assert all(v.validate_steps(p.steps, p.inventory).ok for p in a)
    assert [len(p.steps) for p in pairs(0, 300)].count(2) > 80


def assert_ids_named(pairs: Pairs, separators: str) -> None:
    """Every object a protocol names appears in its sentence as kind, one of ``separators``, letter."""
    for p in pairs(0, 300):
        for oid in step_ids(p.steps):
            kind, letter = oid.rsplit("_", 1)
            assert re.search(rf"\b{kind}[{separators}]{letter}\b", p.text, re.IGNORECASE), (oid, p.text)
