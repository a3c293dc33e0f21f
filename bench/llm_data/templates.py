"""Seeded NL -> XDL dataset generator (paper Section IV-A3, extended with varied sentence structures).

Each sample is built from its ground truth: steps are drawn first (six operators, volumes 1-20 mL,
temperatures 0-20 °C plus 20-80 °C, times 1-30 s, four instances A-D per kind, 30/40/30% one/two/
three-step commands), an inventory that makes the protocol feasible is derived from them, and the text
is realised from the steps with a split's synonyms and sentence templates.

Splits: ``train`` and ``iid`` share synonyms and templates (different seeds); ``heldout`` uses verbs,
templates, connectives, number words, pronouns ("it", "the same flask") and reordering ("before
stirring X, add ...") that never occur in ``train``. ``TRAIN_LEXICON``/``HELDOUT_LEXICON`` are disjoint,
which a test checks.

    pairs = xdl_pairs(seed=0, n=200, split="heldout")
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from models import load_labware
from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Operator, Step, Stir, Transfer
from services.llm.lexicon import TRAIN_LEXICON
from services.llm.units import format_number
from services.llm.validator import Validator

Split = Literal["train", "iid", "heldout", "novel", "fair", "blind"]
_VALIDATOR = Validator()
VESSELS = ("beaker", "flask", "tube", "bottle")
LETTERS = ("A", "B", "C", "D")
REAGENTS = ("water", "ethanol", "methanol", "acetone", "brine", "toluene", "hexane", "buffer")

HELDOUT_LEXICON: dict[Operator, tuple[tuple[str, str], ...]] = {
    "Add": (("introduce", "introducing"), ("charge", "charging")),
    "Transfer": (("decant", "decanting"), ("pipette", "pipetting")),
    "Stir": (("agitate", "agitating"), ("swirl", "swirling")),
    "HeatChill": (("warm", "warming"), ("chill", "chilling"), ("incubate", "incubating")),
    "CleanVessel": (("rinse", "rinsing"), ("scrub", "scrubbing")),
    "Move": (("relocate", "relocating"), ("carry", "carrying")),
}
NOVEL_LEXICON: dict[Operator, tuple[tuple[str, str], ...]] = {
    "Add": (("spike", "spiking"),),
    "Transfer": (("siphon", "siphoning"),),
    "Stir": (("whisk", "whisking"),),
    "HeatChill": (("thermostat", "thermostatting"),),
    "CleanVessel": (("sluice", "sluicing"),),
    "Move": (("ferry", "ferrying"),),
}
"""Verbs written after the structured parser's lexicon and kept out of it: the ``novel`` split (held-out
templates with these verbs) measures what the parser does with a verb it has never seen."""
_JOIN = {"train": (" then ", ", then ", " and then "), "heldout": (", after that ", "; next, ", ". Afterwards, ")}
_PREFIX = {"train": ("", "", "please "), "heldout": ("could you ", "I need you to ", "")}
_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 8: "eight", 10: "ten", 12: "twelve",
          15: "fifteen", 20: "twenty", 25: "twenty-five", 30: "thirty"}


@dataclass(frozen=True)
class XdlPair:
    """One sample: the instruction, the inventory it refers to, and the ground-truth steps."""

    text: str
    inventory: tuple[InventoryItem, ...]
    steps: tuple[Step, ...]
    split: Split


def _steps(rng: random.Random) -> list[Step]:
    n = rng.choices((1, 2, 3), weights=(30, 40, 30))[0]
    kinds = rng.sample(VESSELS, 3)
    ids = [f"{k}_{rng.choice(LETTERS)}" for k in kinds]
    out: list[Step] = []
    focus = ids[0]
    for _ in range(n):
        op: Operator = rng.choice(("Add", "Transfer", "Stir", "HeatChill", "CleanVessel", "Move"))
        # a step on the previous focus half the time, so that pronouns have something to refer to
        v = focus if rng.random() < 0.5 and not focus.startswith("box_") else rng.choice(ids)
        vol = float(rng.randint(1, 20)) if rng.random() < 0.8 else rng.randint(2, 39) / 2
        if op == "Add":
            out.append(Add(vessel=v, reagent=rng.choice(REAGENTS), volume_ml=vol))
        elif op == "Transfer":
            other = rng.choice([i for i in ids if i != v])
            out.append(Transfer(from_vessel=other, to_vessel=v, volume_ml=vol))
        elif op == "Stir":
            rpm = rng.choice((None, 200.0, 300.0, 500.0, 800.0))
            t = float(rng.randint(1, 30))
            out.append(Stir(vessel=v, time_s=t) if rpm is None else Stir(vessel=v, time_s=t, stir_speed_rpm=rpm))
        elif op == "HeatChill":
            temp = float(rng.randint(0, 20)) if rng.random() < 0.6 else float(rng.randint(21, 80))
            out.append(HeatChill(vessel=v, temp_c=temp, time_s=float(rng.randint(1, 30))))
        elif op == "CleanVessel":
            out.append(CleanVessel(vessel=v, solvent=rng.choice((None, "water", "ethanol", "acetone"))))
        else:
            obj = v if rng.random() < 0.7 else f"box_{rng.choice(LETTERS)}"
            place = rng.choice([f"G{i}" for i in (1, 2, 3, 4, 6, 7, 9, 10, 11, 12)] + ["stirrer", "scale"])
            out.append(Move(object=obj, place=place))
        focus = {Transfer: lambda s: s.to_vessel, Move: lambda s: s.object}.get(type(out[-1]),
                                                                               lambda s: s.vessel)(out[-1])
    return out


def feasible_inventory(steps: list[Step], rng: random.Random) -> tuple[InventoryItem, ...]:
    """An inventory in which ``steps`` are feasible: sources and stirred/heated vessels start with
    enough liquid, added/received volumes fit the capacities (volumes are shrunk where they would not)."""
    labware = load_labware()
    ids: list[str] = []
    for s in steps:
        for oid in (getattr(s, a, None) for a in ("vessel", "from_vessel", "to_vessel", "object")):
            if isinstance(oid, str) and oid not in ids:
                ids.append(oid)
    cap = {i: labware.kinds[i.rsplit("_", 1)[0]].capacity_ml for i in ids}
    start = {i: 0.0 for i in ids}
    vol = dict(start)
    for s in steps:
        if isinstance(s, Add):
            if vol[s.vessel] + s.volume_ml > cap[s.vessel]:
                raise _Redraw
            vol[s.vessel] += s.volume_ml
        elif isinstance(s, Transfer):
            if vol[s.from_vessel] < s.volume_ml:
                need = s.volume_ml - vol[s.from_vessel]
                if start[s.from_vessel] + need > cap[s.from_vessel] or vol[s.from_vessel] + need > cap[s.from_vessel]:
                    raise _Redraw
                start[s.from_vessel] += need
                vol[s.from_vessel] += need
            if vol[s.to_vessel] + s.volume_ml > cap[s.to_vessel]:
                raise _Redraw
            vol[s.from_vessel] -= s.volume_ml
            vol[s.to_vessel] += s.volume_ml
        elif isinstance(s, Stir | HeatChill) and vol[s.vessel] <= 0:
            start[s.vessel] += 5.0
            vol[s.vessel] += 5.0
        elif isinstance(s, CleanVessel):
            vol[s.vessel] = 0.0
    # distractors: other kinds only, so that "the bottle" stays unique when the text uses it
    extra = [f"{k}_{rng.choice(LETTERS)}" for k in VESSELS if not any(i.startswith(k + "_") for i in ids)]
    items = [InventoryItem(id=i, kind=i.rsplit("_", 1)[0], volume_ml=start[i],
                           reagent="water" if start[i] > 0 else None) for i in ids]
    items += [InventoryItem(id=i, kind=i.rsplit("_", 1)[0]) for i in extra[: rng.randint(0, len(extra))]]
    return tuple(items)


class _Redraw(Exception):
    pass


def _digits_or_words(x: float, rng: random.Random, allow_words: bool) -> str:
    """``x`` in digits, or (with ``allow_words``, half the time, for a whole number ``_WORDS`` spells) in words."""
    if allow_words and x == int(x) and int(x) in _WORDS and rng.random() < 0.5:
        return _WORDS[int(x)]
    return format_number(x)


def _time(t: float, rng: random.Random, split: Split) -> str:
    if split == "heldout":
        if t == 30 and rng.random() < 0.7:
            return "half a minute"
        r = rng.random()
        if r < 0.4:
            return f"{_digits_or_words(t, rng, True)} seconds"
        return rng.choice((f"{format_number(t)} sec", f"{format_number(t)}s", f"{format_number(t / 60)} min")
                          if t % 6 == 0 else (f"{format_number(t)} sec", f"{format_number(t)}s"))
    return rng.choice((f"{format_number(t)} s", f"{format_number(t)} seconds"))


def _vol(v: float, rng: random.Random, split: Split) -> str:
    if split == "heldout":
        return rng.choice((f"{_digits_or_words(v, rng, True)} millilitres", f"{format_number(v)}mL",
                           f"{format_number(v)} cc"))
    return rng.choice((f"{format_number(v)} mL", f"{format_number(v)} ml"))


def _temp(c: float, rng: random.Random, split: Split) -> str:
    if split == "heldout":
        return rng.choice((f"{format_number(c)} degrees", f"{format_number(c)}C", f"{format_number(c)} degrees Celsius"))
    return rng.choice((f"{format_number(c)} °C", f"{format_number(c)} C"))


def _place(p: str, rng: random.Random, split: Split) -> str:
    if p in ("stirrer", "scale"):
        return rng.choice(("the stirrer", "the stir plate") if p == "stirrer" else ("the scale", "the balance")) \
            if split == "heldout" else f"the {p}"
    n = int(p[1:])
    if split == "heldout":
        corner = {1: "the front left corner", 4: "the front right corner", 9: "the back left corner",
                  12: "the back right corner"}.get(n)
        return corner if corner and rng.random() < 0.5 else rng.choice((f"cell {n}", f"grid cell {n}"))
    return rng.choice((p, f"grid {p}"))


def _ref(oid: str, prev_focus: str | None, rng: random.Random, split: Split) -> str:
    if split == "heldout" and oid == prev_focus:
        r = rng.random()
        if r < 0.4:
            return "it"
        if r < 0.7:
            return f"the same {oid.rsplit('_', 1)[0]}"
    if split == "heldout" and rng.random() < 0.3:
        k, x = oid.rsplit("_", 1)
        return f"{k} {x}"
    return oid


def _clause(s: Step, verb: str, prev: str | None, rng: random.Random, split: Split) -> str:
    def r(o: str) -> str:
        return _ref(o, prev, rng, split)

    h = split == "heldout"
    match s:
        case Add(vessel=v, reagent=g, volume_ml=x):
            if h and verb == "charging" or h and verb == "charge":
                return f"{verb} {r(v)} with {_vol(x, rng, split)} of {g}"
            return f"{verb} {_vol(x, rng, split)} of {g} {'in' if h else rng.choice(('to', 'into'))} {r(v)}"
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
            return f"{verb} {_vol(x, rng, split)} {'out of' if h else 'from'} {r(a)} into {r(b)}"
        case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
            speed = "" if rpm == 250.0 else f" at {format_number(rpm)} {'RPM' if h else 'rpm'}"
            return f"{verb} {r(v)}{speed} for {_time(t, rng, split)}"
        case HeatChill(vessel=v, temp_c=c, time_s=t):
            return f"{verb} {r(v)} {'at' if h else 'to'} {_temp(c, rng, split)} for {_time(t, rng, split)}"
        case CleanVessel(vessel=v, solvent=sol):
            return f"{verb} {r(v)}" + ("" if sol is None else f" {'using' if h else 'with'} {sol}")
        case Move(object=o, place=p):
            return f"{verb} {r(o)} {'over to' if h else 'to'} {_place(p, rng, split)}"
    raise AssertionError(s)


def _verb_for(s: Step, rng: random.Random, split: Split, gerund: bool) -> str:
    lex = NOVEL_LEXICON if split == "novel" else HELDOUT_LEXICON if split == "heldout" else TRAIN_LEXICON
    op = type(s).__name__
    if op == "HeatChill" and isinstance(s, HeatChill):
        # "warm" for a target above room temperature, "chill" below: the verb must agree with the number
        cands = [v for v in lex["HeatChill"] if (v[0] in ("heat", "warm")) == (s.temp_c >= 25)
                 or v[0] in ("incubate", "thermostat")]
        imp, ger = rng.choice(cands)
    else:
        imp, ger = rng.choice(lex[op])  # type: ignore[index]
    return ger if gerund else imp


def _focus(s: Step) -> str:
    return s.to_vessel if isinstance(s, Transfer) else s.object if isinstance(s, Move) else s.vessel


def realise(steps: list[Step], rng: random.Random, split: Split) -> str:
    """The instruction text for ``steps`` in ``split``'s phrasing."""
    eval_split: Split = "heldout" if split in ("heldout", "novel") else "train"
    vsplit: Split = "novel" if split == "novel" else eval_split
    prev: str | None = None
    parts: list[str] = []
    for s in steps:
        parts.append(_clause(s, _verb_for(s, rng, vsplit, False), prev, rng, eval_split))
        prev = _focus(s)
    if eval_split == "heldout" and len(steps) == 2 and rng.random() < 0.5:
        # reordered: "before <gerund 2>, <1>" or "<2> after <gerund 1>"; refer by id (no cataphora)
        a = _clause(steps[0], _verb_for(steps[0], rng, vsplit, False), None, rng, "heldout")
        if rng.random() < 0.5:
            b = _clause(steps[1], _verb_for(steps[1], rng, vsplit, True), None, rng, "heldout")
            return f"before {b}, {a}"
        b = _clause(steps[1], _verb_for(steps[1], rng, vsplit, False), None, rng, "heldout")
        a = _clause(steps[0], _verb_for(steps[0], rng, vsplit, True), None, rng, "heldout")
        return f"{b} after {a}"
    text = parts[0]
    for p in parts[1:]:
        text += rng.choice(_JOIN[eval_split]) + p
    text = rng.choice(_PREFIX[eval_split]) + text
    return text[0].upper() + text[1:]


def draw_pairs(rng: random.Random, n: int, phrase: Callable[[list[Step], random.Random], str],
               split: Split) -> list[XdlPair]:
    """``n`` feasible protocols drawn from ``rng``, each worded by ``phrase`` and recorded as ``split``."""
    out: list[XdlPair] = []
    while len(out) < n:
        steps = _steps(rng)
        try:
            inv = feasible_inventory(steps, rng)
        except _Redraw:
            continue
        if not _VALIDATOR.validate_steps(steps, inv).ok:
            continue
        out.append(XdlPair(phrase(steps, rng), inv, tuple(steps), split))
    return out


def xdl_pairs(seed: int, n: int, split: Split) -> list[XdlPair]:
    """``n`` samples of ``split``, deterministic in ``seed`` (splits use disjoint seed streams)."""
    return draw_pairs(random.Random(f"xdl/{split}/{seed}"), n, lambda steps, rng: realise(steps, rng, split), split)

