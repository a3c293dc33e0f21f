"""The ``indirect`` split: verbs, sentence templates and spellings written by a second engineer (issue 6)
without reference to the structured parser's lexicon. It is a DEVELOPMENT split: the parser's
slot-driven rules are tuned on its failures, so its figure is a tuning figure, not a test. The
test split is ``blind`` (bench/llm_data/blind.py), which nobody tunes on.

It reuses the ground-truth step sampler and the feasible inventories of ``templates``, so it measures
phrasing only. What it adds over ``heldout``: new verbs, sentence shapes where the operator is not the first
word ("beaker_A needs 5 mL of water", "let flask_B spin for 20 s", "give tube_C a rinse"), new unit spellings
("revs per minute", "degC", "secs"), new connectives, and cataphora ("before vortexing it, add ... to
beaker_A").

    pairs = indirect_pairs(seed=0, n=200)
"""

from __future__ import annotations

import random

from bench.llm_data.templates import XdlPair, draw_pairs
from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number

# operator -> (imperative, gerund); written for this split only
INDIRECT_VERBS: dict[str, tuple[tuple[str, str], ...]] = {
    "Add": (("squirt", "squirting"), ("drip", "dripping"), ("meter", "metering"), ("aliquot", "aliquoting")),
    "Transfer": (("tip", "tipping"), ("drain", "draining"), ("syringe", "syringing"), ("funnel", "funnelling")),
    "Stir": (("vortex", "vortexing"), ("spin", "spinning"), ("churn", "churning"), ("whirl", "whirling")),
    "HeatChill": (("temper", "tempering"), ("equilibrate", "equilibrating"), ("thermalize", "thermalizing")),
    "CleanVessel": (("purge", "purging"), ("decontaminate", "decontaminating"), ("sanitize", "sanitizing"),
                    ("swab", "swabbing")),
    "Move": (("slide", "sliding"), ("shuttle", "shuttling"), ("reposition", "repositioning"),
             ("drag", "dragging")),
}
_NOUNS: dict[str, tuple[str, ...]] = {"Stir": ("spin", "whirl", "quick stir"),
                                   "CleanVessel": ("wipe-down", "rinse", "once-over")}
"""Nouns for the "give X a ..." templates."""
_JOINS = (", followed by ", "; once that is done, ", ", and subsequently ", ". Following that, ", " and ")
_OPENERS = ("", "", "kindly ", "go ahead and ", "we should ")
_NUMS = {2: "two", 3: "three", 5: "five", 7: "seven", 9: "nine", 10: "ten", 11: "eleven", 14: "fourteen",
         16: "sixteen", 18: "eighteen", 20: "twenty", 40: "forty", 50: "fifty", 60: "sixty"}


def _digits_or_words(x: float, rng: random.Random) -> str:
    """``x`` in digits, or (three times in ten, for a whole number ``_NUMS`` spells) in words."""
    if x == int(x) and int(x) in _NUMS and rng.random() < 0.3:
        return _NUMS[int(x)]
    return format_number(x)


def _vol(v: float, rng: random.Random) -> str:
    return rng.choice((f"{_digits_or_words(v, rng)} milliliters", f"{format_number(v)}ml", f"{format_number(v)} mL",
                       f"{format_number(v)} mls"))


def _time(t: float, rng: random.Random) -> str:
    opts = [f"{_digits_or_words(t, rng)} secs", f"{format_number(t)} s", f"{_digits_or_words(t, rng)} seconds"]
    if t % 15 == 0:
        opts.append(f"{format_number(t / 60)} minutes")
    return rng.choice(opts)


def _temp(c: float, rng: random.Random) -> str:
    return rng.choice((f"{format_number(c)} degC", f"{format_number(c)} degrees C", f"{format_number(c)}°C"))


def _rpm(r: float, rng: random.Random) -> str:
    return rng.choice((f"{format_number(r)} revs per minute", f"{format_number(r)} rpm",
                       f"{format_number(r)} revolutions per minute"))


def _place(p: str, rng: random.Random) -> str:
    if p == "stirrer":
        return rng.choice(("the stirring hotplate", "the stirrer"))
    if p == "scale":
        return rng.choice(("the weighing scale", "the scale"))
    n = int(p[1:])
    corner = {1: "the front-left corner", 4: "the front-right corner", 9: "the far left corner",
              12: "the far right corner"}.get(n)
    if corner and rng.random() < 0.4:
        return corner
    return rng.choice((f"square {n}", f"location G{n}", f"position {n}"))


def _ref(oid: str, prev: str | None, rng: random.Random) -> str:
    kind, letter = oid.rsplit("_", 1)
    if oid == prev:
        r = rng.random()
        if r < 0.35:
            return "it"
        if r < 0.6:
            return f"that {kind}"
    return oid if rng.random() < 0.7 else f"{kind} {letter}"


def _clause(s: Step, prev: str | None, rng: random.Random) -> str:
    op = type(s).__name__
    imp, _ = rng.choice(INDIRECT_VERBS[op])

    def r(o: str) -> str:
        return _ref(o, prev, rng)

    match s:
        case Add(vessel=v, reagent=g, volume_ml=x):
            return rng.choice((f"{imp} {_vol(x, rng)} of {g} into {r(v)}", f"{r(v)} needs {_vol(x, rng)} of {g}",
                               f"I want {_vol(x, rng)} of {g} in {r(v)}"))
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
            return rng.choice((f"{imp} {_vol(x, rng)} from {r(a)} over into {r(b)}",
                               f"{r(b)} should receive {_vol(x, rng)} from {r(a)}",
                               f"{imp} {_vol(x, rng)} of the liquid in {r(a)} into {r(b)}"))
        case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
            speed = "" if rpm == 250.0 else f" at {_rpm(rpm, rng)}"
            return rng.choice((f"{imp} {r(v)}{speed} for {_time(t, rng)}", f"let {r(v)} {imp} for {_time(t, rng)}{speed}",
                               f"give {r(v)} a {rng.choice(_NOUNS['Stir'])} for {_time(t, rng)}{speed}"))
        case HeatChill(vessel=v, temp_c=c, time_s=t):
            return rng.choice((f"{imp} {r(v)} at {_temp(c, rng)} for {_time(t, rng)}",
                               f"bring {r(v)} to {_temp(c, rng)} and hold it there for {_time(t, rng)}",
                               f"{r(v)} should sit at {_temp(c, rng)} for {_time(t, rng)}"))
        case CleanVessel(vessel=v, solvent=sol):
            w = "" if sol is None else f" with {sol}"
            return rng.choice((f"{imp} {r(v)}{w}", f"give {r(v)} a {rng.choice(_NOUNS['CleanVessel'])}{w}",
                               f"{imp} {r(v)} out{w}"))
        case Move(object=o, place=p):
            return rng.choice((f"{imp} {r(o)} onto {_place(p, rng)}", f"{r(o)} goes to {_place(p, rng)}",
                               f"get {r(o)} over to {_place(p, rng)}"))
    raise AssertionError(s)


def _focus(s: Step) -> str:
    return s.to_vessel if isinstance(s, Transfer) else s.object if isinstance(s, Move) else s.vessel


def indirect_realise(steps: list[Step], rng: random.Random) -> str:
    """Instruction text for ``steps`` with this split's phrasing."""
    if (len(steps) == 2 and isinstance(steps[1], Stir | CleanVessel) and isinstance(steps[0], Add)
            and steps[1].vessel == steps[0].vessel
            and not (isinstance(steps[1], CleanVessel) and steps[1].solvent is not None) and rng.random() < 0.5):
        # cataphora: the pronoun comes before the object it means
        s2 = steps[1]
        _, ger = rng.choice(INDIRECT_VERBS[type(s2).__name__])
        tail = f" for {_time(s2.time_s, rng)}" if isinstance(s2, Stir) else ""
        if isinstance(s2, Stir) and s2.stir_speed_rpm != 250.0:
            tail += f" at {_rpm(s2.stir_speed_rpm, rng)}"
        return f"before {ger} it{tail}, {_clause(steps[0], None, rng)}"
    prev: str | None = None
    parts: list[str] = []
    for s in steps:
        parts.append(_clause(s, prev, rng))
        prev = _focus(s)
    text = parts[0]
    for p in parts[1:]:
        text += rng.choice(_JOINS) + p
    text = rng.choice(_OPENERS) + text
    return text[0].upper() + text[1:]


def indirect_pairs(seed: int, n: int) -> list[XdlPair]:
    """``n`` samples, deterministic in ``seed`` (its own seed stream). ``split`` is recorded as ``heldout``."""
    return draw_pairs(random.Random(f"xdl/fair/{seed}"), n, indirect_realise, "heldout")
