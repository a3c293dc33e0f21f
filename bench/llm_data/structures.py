"""The ``structures`` development split: a chemist's sentence structures, written without reading the parser.

Ground truth comes from ``templates.draw_pairs`` (the same step mix as every split); a third of the Stir and
HeatChill times are stretched to whole or half minutes (at most 15 min), as in the chatty split. What it adds over the other
dev splits is mostly sentence STRUCTURE:

- ``paper``: an experimental section pasted as the protocol: past-tense passives ("To beaker_A was added water
  (5.0 mL, 278 mmol)", "the mixture was stirred for a further 20 s"), subject ellipsis ("flask_B was placed on
  the stirrer and stirred for 20 s");
- ``form``: key-value records under a title that carries numbers ("Run 12 - dilution", "Stir | vessel: flask_B |
  t = 00:20 (mm:ss) | rpm: 300", "T (°C): 60", "vol (mL): 5"), with lettered or bracketed step marks;
- ``ordered``: order words and participles ("Having moved bottle_A to G4, ...", "..., but only after adding ...",
  "... once 5 mL of water has been added to beaker_A", "..., and only then ...", "(rinse tube_C first)") and
  arrow-separated steps, some of them headless fragments ("a 20-second stir of flask_B at 300 rpm");
- ``grouped``: one verb for two steps (gapping: "move box_A to G4 and flask_B to G6", "add 5 and 3 mL of water to
  beaker_A and flask_B, respectively", "rinse tube_C twice with acetone"), or one vessel heading two steps
  ("flask_B: add 5 mL water, then stir for 20 s").

Verbs none of the other dev splits used (pump, draw off, pour off, carry over, treat, quench, trickle, condition, preheat,
precool, refrigerate, degrease, stage, mount, seat, deposit, return, ...), some crossing operators ("pour 5 mL of
water into beaker_A" is an Add, "load flask_B onto the balance" a Move, "place beaker_A in a 60 °C bath for 20 s"
a HeatChill), and the spellings of ``structure_words``. Every sentence names every value exactly and every object by
its id at least once; a reference back ("it", "the mixture", "the receiving flask") means one object only.

The parser is tuned on its seeds 0-3; seeds 4-5 are not tuned on.

    pairs = structures_pairs(seed=0, n=100)
"""

from __future__ import annotations

import random
from collections.abc import Callable

import msgspec

from bench.llm_data.structure_forms import can_group, form_line, grouped, nominal, paper
from bench.llm_data.structure_words import Refs, slots
from bench.llm_data.templates import XdlPair, draw_pairs
from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer

# (imperative, gerund, past participle, active pattern, passive pattern or ""): {V} is the verb in the form
# asked for; slots {q} {r} {v} {src} {dst} {tail} {c} {t} {sv} {o} {p} {adv}
_Entry = tuple[str, str, str, str, str]
_ADD: tuple[_Entry, ...] = (
    ("add", "adding", "added", "{V} {q} of {r}{adv} to {v}", "{q} of {r} {be} added to {v}"),
    ("pour", "pouring", "poured", "{V} {q} of {r}{adv} into {v}", "{q} of {r} {be} poured into {v}"),
    ("treat", "treating", "treated", "{V} {v} with {q} of {r}", "{v} {be} treated with {q} of {r}"),
    ("quench", "quenching", "quenched", "{V} {v} with {q} {r}", "{v} {be} quenched with {q} {r}"),
    ("trickle", "trickling", "trickled", "{V} {q} of {r} into {v}", "{q} of {r} {be} trickled into {v}"),
    ("pipet", "pipetting", "pipetted", "{V} {q} {r} into {v}", "{q} {r} {be} pipetted into {v}"),
)
_TRANSFER: tuple[_Entry, ...] = (
    ("transfer", "transferring", "transferred", "{V} {q} from {src} to {dst}", "{q} {be} transferred from {src} to {dst}"),
    ("pump", "pumping", "pumped", "{V} {q} from {src} into {dst}", "{q} {be} pumped from {src} into {dst}"),
    ("draw off", "drawing off", "drawn off", "{V} {q} from {src} into {dst}", "{q} {be} drawn off from {src} into {dst}"),
    ("pour off", "pouring off", "poured off", "{V} {q} from {src} into {dst}", "{q} {be} poured off from {src} into {dst}"),
    ("carry over", "carrying over", "carried over", "{V} {q} from {src} to {dst}",
     "{q} {be} carried over from {src} to {dst}"),
    ("top up", "topping up", "topped up", "{V} {dst} with {q} from {src}", "{dst} {be} topped up with {q} from {src}"),
    ("measure out", "measuring out", "measured out", "{V} {q} from {src} into {dst}", ""),
)
_STIR: tuple[_Entry, ...] = (
    ("stir", "stirring", "stirred", "{V} {v}{adv} {tail}", "{v} {be} stirred {tail}"),
    ("homogenize", "homogenizing", "homogenized", "{V} {v} {tail}", "{v} {be} homogenized {tail}"),
    ("run", "running", "run", "{V} the stir bar in {v} {tail}", ""),
)
# HeatChill: (imperative, gerund, participle, preposition, which temperatures: "hot" > 25, "cold" < 18, "any")
_HEAT = (("heat", "heating", "heated", "to", "hot"), ("warm", "warming", "warmed", "to", "hot"),
         ("preheat", "preheating", "preheated", "to", "hot"), ("cool", "cooling", "cooled", "to", "cold"),
         ("precool", "precooling", "precooled", "to", "cold"), ("condition", "conditioning", "conditioned", "at", "any"),
         ("hold", "holding", "held", "at", "any"), ("bring", "bringing", "brought", "to", "any"),
         ("refrigerate", "refrigerating", "refrigerated", "at", "fridge"))
_CLEAN: tuple[_Entry, ...] = (
    ("clean", "cleaning", "cleaned", "{V} {v}{sv}", "{v} {be} cleaned{sv}"),
    ("rinse down", "rinsing down", "rinsed down", "{V} {v}{sv}", "{v} {be} rinsed down{sv}"),
    ("clean out", "cleaning out", "cleaned out", "{V} {v}{sv}", "{v} {be} cleaned out{sv}"),
    ("flush out", "flushing out", "flushed out", "{V} {v}{sv}", "{v} {be} flushed out{sv}"),
)
_MOVE: tuple[_Entry, ...] = (
    ("move", "moving", "moved", "{V} {o} {to} {p}", "{o} {be} moved {to} {p}"),
    ("position", "positioning", "positioned", "{V} {o} {at} {p}", "{o} {be} positioned {at} {p}"),
    ("stage", "staging", "staged", "{V} {o} {at} {p}", "{o} {be} staged {at} {p}"),
    ("return", "returning", "returned", "{V} {o} to {p}", "{o} {be} returned to {p}"),
    ("deposit", "depositing", "deposited", "{V} {o} {at} {p}", "{o} {be} deposited {at} {p}"),
    ("seat", "seating", "seated", "{V} {o} {at} {p}", "{o} {be} seated {at} {p}"),
)
_STATION_MOVE: tuple[_Entry, ...] = (
    ("mount", "mounting", "mounted", "{V} {o} onto {p}", "{o} {be} mounted on {p}"),
    ("load", "loading", "loaded", "{V} {o} onto {p}", "{o} {be} loaded onto {p}"),
)


def verb_entries(s: Step) -> tuple[_Entry, ...]:
    """The verb entries that can word ``s`` (HeatChill verbs agree with the temperature)."""
    if isinstance(s, HeatChill):
        kind = "hot" if s.temp_c > 25 else "cold" if s.temp_c < 18 else ""
        ok = [h for h in _HEAT if h[4] in ("any", kind) or h[4] == "fridge" and 2 <= s.temp_c <= 8]
        return tuple((i, g, p, f"{{V}} {{v}} {prep} {{c}} for {{t}}", f"{{v}} {{be}} {p} {prep} {{c}} for {{t}}")
                     for i, g, p, prep, _ in ok)
    if isinstance(s, Move) and s.place in ("stirrer", "scale"):
        return _MOVE + _STATION_MOVE
    return {Add: _ADD, Transfer: _TRANSFER, Stir: _STIR, CleanVessel: _CLEAN, Move: _MOVE}[type(s)]


def clause(s: Step, refs: Refs, rng: random.Random, form: str, back: bool = True, euro: bool = False) -> str:
    """``s`` as an imperative ("imp"), a gerund ("ger"), a perfect participle ("pp", after "having") or a passive
    perfect ("perf": "5 mL of water has been added to beaker_A")."""
    entries = verb_entries(s)
    if form == "perf":
        entries = tuple(e for e in entries if e[4])
    imp, ger, pp, active, passive = rng.choice(entries)
    if isinstance(s, HeatChill) and rng.random() < 0.15 and form == "imp":
        active = "place {v} in a {c} bath for {t}"
    if isinstance(s, CleanVessel) and s.solvent is not None and form == "imp" and rng.random() < 0.25:
        active, imp = "{V} {v}", f"{s.solvent}-rinse"
    sl = slots(s, refs, rng, back, euro)
    if form == "perf":
        return passive.format(be="has been", **sl)
    return active.format(V={"imp": imp, "ger": ger, "pp": pp}[form], **sl)


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _stop(text: str) -> str:
    return text if text.endswith((".", "?", "!")) else text + "."


def _pair(a: Step, b: Step, refs: Refs, rng: random.Random) -> str:
    """Two consecutive steps with an explicit order word; reversed shapes name both objects."""
    kind = rng.randrange(7)
    if kind == 0:
        return f"having {clause(a, refs, rng, 'pp')}, {clause(b, refs, rng, 'imp')}"
    if kind == 1:
        tb = clause(b, refs, rng, "imp", False)
        return f"{tb}, but only after {clause(a, refs, rng, 'ger', False)}"
    if kind == 2:
        tb = clause(b, refs, rng, "imp", False)
        return f"{tb} once {clause(a, refs, rng, 'perf', False)}"
    if kind == 3:
        return f"as soon as {clause(a, refs, rng, 'perf')}, {clause(b, refs, rng, 'imp')}"
    if kind == 4:
        tb = clause(b, refs, rng, "imp", False)
        return f"{tb} ({clause(a, refs, rng, 'imp', False)} first)"
    if kind == 5:
        return f"{clause(a, refs, rng, 'imp')}, and only then {clause(b, refs, rng, 'imp')}"
    return f"{clause(a, refs, rng, 'imp')} {rng.choice(('->', '→', '=>'))} {clause(b, refs, rng, 'imp')}"


def _ordered(steps: list[Step], refs: Refs, rng: random.Random) -> str:
    if len(steps) == 1:
        return _stop(_cap(clause(steps[0], refs, rng, "imp") if rng.random() < 0.6 else nominal(steps[0], refs, rng)))
    if rng.random() < 0.3:  # an arrow chain of imperatives and headless fragments
        arrow = rng.choice((" -> ", " → ", " > ", " => "))
        parts = [nominal(s, refs, rng) if rng.random() < 0.5 else clause(s, refs, rng, "imp") for s in steps]
        return _cap(arrow.join(parts))
    if len(steps) == 2:
        return _stop(_cap(_pair(steps[0], steps[1], refs, rng)))
    if rng.random() < 0.5:
        head = _cap(_pair(steps[0], steps[1], refs, rng))
        return f"{_stop(head)} {rng.choice(('Then', 'After that,', 'Finally,'))} {_stop(clause(steps[2], refs, rng, 'imp'))}"
    head = _cap(clause(steps[0], refs, rng, "imp"))
    return f"{_stop(head)} {rng.choice(('Next: ', 'Then '))}{_stop(_pair(steps[1], steps[2], refs, rng))}"


_TITLES = ("Protocol: {w}", "Run {n} - {w}", "Batch {n} {w}", "Exp. {n}:", "Procedure {n} ({w})", "{W}, run #{n}")
_WHAT = ("sample prep", "dilution", "work-up", "cleanup", "set-up")
_MARKS = ("({a}) ", "[{n}] ", "Step {w}: ", "{n}/ ", "{A}) ", "")


def _form(steps: list[Step], refs: Refs, rng: random.Random) -> str:
    euro = rng.random() < 0.4
    title = rng.choice(_TITLES).format(n=rng.randint(2, 48), w=(w := rng.choice(_WHAT)), W=_cap(w))
    mark = rng.choice(_MARKS) if len(steps) > 1 else ""
    lines = [mark.format(a="abc"[k], n=k + 1, w=("one", "two", "three")[k], A="ABC"[k])
             + form_line(s, refs, rng, euro) for k, s in enumerate(steps)]
    return (title + "\n" if rng.random() < 0.8 else "") + "\n".join(lines)


def structures_realise(steps: list[Step], rng: random.Random) -> str:
    """One instruction for ``steps`` in one of this split's four structures."""
    ids = [getattr(s, a) for s in steps for a in ("vessel", "from_vessel", "to_vessel", "object") if hasattr(s, a)]
    kinds = [i.rsplit("_", 1)[0] for i in set(ids)]
    refs = Refs(rng, {k for k in kinds if kinds.count(k) > 1})
    style = rng.choices(("paper", "form", "ordered", "grouped"), weights=(25, 25, 30, 20))[0]
    if any(type(a) is type(b) for a, b in zip(steps, steps[1:], strict=False)) and rng.random() < 0.4:
        style = "grouped"  # one verb for two steps wherever the protocol allows it
    if style == "grouped":
        k = next((k for k in range(len(steps) - 1) if can_group(steps[k], steps[k + 1])), None)
        if k is not None:
            lead = [clause(s, refs, rng, "imp") for s in steps[:k]]
            g = grouped(steps[k], steps[k + 1], refs, rng)
            tail = [clause(s, refs, rng, "imp") for s in steps[k + 2:]]
            return _stop(_cap(", then ".join(lead + [g] + tail)))
        style = "ordered"
    realise: dict[str, Callable[[list[Step], Refs, random.Random], str]] = {
        "paper": paper, "form": _form, "ordered": _ordered}
    return realise[style](steps, refs, rng)


def _stretch(s: Step, rng: random.Random) -> Step:
    """A third of Stir/HeatChill times become whole or half minutes (at most 15 min)."""
    if isinstance(s, Stir | HeatChill) and rng.random() < 0.33:
        return msgspec.structs.replace(s, time_s=min(900.0, s.time_s * rng.choice((30.0, 60.0))))
    return s


def structures_pairs(seed: int, n: int) -> list[XdlPair]:
    """``n`` feasible samples in this split's styles, deterministic in ``seed`` (stream ``xdl/dev6/{seed}``)."""
    rng = random.Random(f"xdl/dev6/{seed}")
    out: list[XdlPair] = []
    for p in draw_pairs(rng, n, lambda steps, r: "", "heldout"):
        steps = [_stretch(s, rng) for s in p.steps]
        out.append(XdlPair(structures_realise(steps, rng), p.inventory, tuple(steps), "heldout"))
    return out
