"""The ``passive`` split: a development set (issue 6) written as another chemist types, without
reference to the parser's internals and without copying any other split's templates.

What it adds over ``indirect``: passive voice ("5 mL of EtOH is to be delivered to beaker_A"), object first
("as for flask B, shake it for 20 s", "tube_C: load ..."), purpose clauses ("to dissolve the solid, ..."),
reversed order ("..., but before that, ..."), numbered lists ("1) ... 2) ..."), pronouns across clauses ("it",
"the same flask"), number words ("seven and a half millilitres", "three hundred rpm"), more unit spellings
(cc, µL, sec, min, deg C, degrees Celsius, rev/min), reagent synonyms (EtOH, MeOH, PhMe, H2O), station names
("the balance", "the stirrer plate") and cells ("cell 9", "slot G9"). Every sentence carries all of its
protocol: a pronoun only ever means an object of the clause just before it (in text order), and "the same
<kind>" only a kind already named once.

It is a DEVELOPMENT split (the parser is tuned on it); the test split stays ``blind``.

    pairs = passive_pairs(seed=0, n=200)
"""

from __future__ import annotations

import random
from collections.abc import Callable

from bench.llm_data.templates import XdlPair, draw_pairs
from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number

# operator -> (imperative, past participle); phrasal and cross-operator verbs are on purpose
PASSIVE_VERBS: dict[str, tuple[tuple[str, str], ...]] = {
    "Add": (("deliver", "delivered"), ("inject", "injected"), ("load", "loaded"), ("put", "put"), ("feed", "fed")),
    "Transfer": (("send", "sent"), ("pass", "passed"), ("empty", "emptied"), ("run", "run")),
    "Stir": (("shake", "shaken"), ("blend", "blended"), ("homogenise", "homogenised"), ("rock", "rocked")),
    "HeatChill": (("hold", "held"), ("keep", "kept"), ("maintain", "maintained"), ("leave", "left")),
    "CleanVessel": (("flush", "flushed"), ("cleanse", "cleansed"), ("scour", "scoured"), ("wipe out", "wiped out"),
                    ("empty and rinse", "emptied and rinsed")),
    "Move": (("shift", "shifted"), ("transport", "transported"), ("park", "parked"), ("bring", "brought"),
             ("put", "put")),
}
_HOT = (("heat up", "heated up"), ("warm up", "warmed up"))
_COLD = (("cool down", "cooled down"), ("bring down", "brought down"))
_REAGENTS = {"water": ("water", "H2O", "deionised water"), "ethanol": ("ethanol", "EtOH", "ethyl alcohol"),
             "methanol": ("methanol", "MeOH", "methyl alcohol"), "acetone": ("acetone",),
             "brine": ("brine", "saturated brine"), "toluene": ("toluene", "PhMe"), "hexane": ("hexane", "n-hexane"),
             "buffer": ("buffer", "buffer solution")}
_PURPOSE = {"Add": ("to start the reaction", "to dilute the sample"),
            "Transfer": ("to split the batch", "for the workup"),
            "Stir": ("to dissolve the solid", "so that everything is homogeneous"),
            "HeatChill": ("to let the product crystallise", "so the reaction can proceed"),
            "CleanVessel": ("so that it can be reused", "to remove any residue"),
            "Move": ("to make room", "to clear the work area")}
_JOINS = (", then ", ". Then ", "; after that, ", ", and once that is done, ", ". Next, ", " and then ")
_OPENERS = ("", "", "", "please ", "could you ", "I'd like you to ", "ok, ")
_IMPERATIVE = {v.split()[0] for vs in (*PASSIVE_VERBS.values(), _HOT, _COLD) for v, _ in vs} | {
    "fill", "take", "add", "run", "set", "get", "have", "pick"}
"""First words after which an opener such as "could you" reads as English."""
_UNITS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8, "nine": 9,
          "ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13, "fourteen": 14, "fifteen": 15, "sixteen": 16,
          "seventeen": 17, "eighteen": 18, "nineteen": 19}
_TENS = {"twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60, "seventy": 70, "eighty": 80}


def number_words(n: int) -> str:
    """English words for 0 <= n < 1000 in multiples that this split needs: 7 -> "seven", 45 -> "forty-five",
    300 -> "three hundred". Raises ValueError outside that range."""
    if not 0 <= n < 1000:
        raise ValueError(f"no words for {n}")
    if n == 0:
        return "zero"
    words = {v: k for k, v in (_UNITS | _TENS).items()}
    hundreds, rest = divmod(n, 100)
    out = [f"{words[hundreds]} hundred"] if hundreds else []
    if rest:
        tens, unit = divmod(rest, 10)
        out.append(words[rest] if rest in words else f"{words[tens * 10]}-{words[unit]}")
    return " and ".join(out)


def _digits_or_words(x: float, rng: random.Random, p: float = 0.3) -> str:
    """``x`` in digits, or (each with probability ``p``) a whole number or a half in words: "seven and a half"."""
    if x == int(x) and rng.random() < p:
        return number_words(int(x))
    if x * 2 == int(x * 2) and x != int(x) and rng.random() < p:
        return f"{number_words(int(x))} and a half" if int(x) else "half a"
    return format_number(x)


def _vol(v: float, rng: random.Random) -> str:
    r = rng.random()
    if r < 0.1:
        return f"{format_number(v * 1000)} {rng.choice(('µL', 'uL', 'microlitres'))}"
    if r < 0.2:
        return f"{format_number(v)} cc"
    num = _digits_or_words(v, rng)
    if num == "half a":
        return "half a millilitre"
    if not num[0].isdigit():
        return f"{num} {rng.choice(('millilitres', 'milliliters', 'mL'))}"
    return rng.choice((f"{num} mL", f"{num}mL", f"{num} ml", f"{num} millilitres"))


def _time(t: float, rng: random.Random) -> str:
    if t == 30 and rng.random() < 0.4:
        return rng.choice(("half a minute", "0.5 min", "30 sec"))
    if t == 15 and rng.random() < 0.3:
        return "0.25 min"
    num = _digits_or_words(t, rng)
    if not num[0].isdigit():
        return f"{num} seconds"
    return rng.choice((f"{num} s", f"{num}s", f"{num} sec", f"{num} seconds"))


def _temp(c: float, rng: random.Random) -> str:
    num = _digits_or_words(c, rng, 0.2)
    if not num[0].isdigit():
        return f"{num} degrees Celsius"
    return rng.choice((f"{num} °C", f"{num}°C", f"{num} deg C", f"{num} C", f"{num} degrees Celsius"))


def _rpm(r: float, rng: random.Random) -> str:
    num = _digits_or_words(r, rng, 0.2)
    return f"{num} {rng.choice(('rpm', 'RPM', 'rev/min'))}"


def _place(p: str, rng: random.Random) -> str:
    if p == "stirrer":
        return rng.choice(("the stirrer plate", "the stir plate", "the magnetic stirrer", "the stirrer"))
    if p == "scale":
        return rng.choice(("the balance", "the scale", "the weighing balance"))
    n = int(p[1:])
    return rng.choice((f"cell {n}", f"slot {p}", p, f"grid position {n}", f"cell {number_words(n)}"))


def _reagent(g: str, rng: random.Random) -> str:
    return rng.choice(_REAGENTS[g])


class _Refs:
    """How an object is written: its id (``beaker_A`` or ``beaker A``), "it" for the object of the clause
    just before (in text order), or "the same <kind>" once that kind has been named."""

    def __init__(self, rng: random.Random, steps: list[Step]) -> None:
        self.rng = rng
        self.prev: str | None = None
        self.named: set[str] = set()
        ids = [o for s in steps for o in _objects(s)]
        self.unique_kind = {o for o in ids if sum(i.split("_")[0] == o.split("_")[0] for i in set(ids)) == 1}

    def __call__(self, oid: str, pronoun_ok: bool = True) -> str:
        kind, letter = oid.rsplit("_", 1)
        r = self.rng.random()
        if pronoun_ok and oid == self.prev and r < 0.4:
            return "it"
        if oid in self.named and oid in self.unique_kind and r < 0.6:
            return f"the same {kind}"
        self.named.add(oid)
        return oid if self.rng.random() < 0.6 else f"{kind} {letter}"

    def done(self, s: Step) -> None:
        objs = _objects(s)
        # "it" after a Transfer would be ambiguous between its two vessels: only single-object clauses
        self.prev = objs[0] if len(objs) == 1 else None


def _objects(s: Step) -> list[str]:
    match s:
        case Transfer(from_vessel=a, to_vessel=b):
            return [a, b]
        case Move(object=o):
            return [o]
        case Add(vessel=v) | Stir(vessel=v) | HeatChill(vessel=v) | CleanVessel(vessel=v):
            return [v]
    raise AssertionError(s)


def _clause(s: Step, ref: _Refs, rng: random.Random) -> str:
    """One step as a clause, in one of several shapes (active, passive, object first)."""
    op = type(s).__name__
    imp, pp = rng.choice(PASSIVE_VERBS[op])
    shapes: list[Callable[[], str]]
    match s:
        case Add(vessel=v, reagent=g, volume_ml=x):
            shapes = [lambda: f"{imp} {_vol(x, rng)} of {_reagent(g, rng)} into {ref(v)}",
                      lambda: f"{_vol(x, rng)} of {_reagent(g, rng)} is to be {pp} into {ref(v)}",
                      lambda: f"{ref(v, False)}: {imp} {_vol(x, rng)} of {_reagent(g, rng)}",
                      lambda: f"fill {ref(v)} with {_vol(x, rng)} of {_reagent(g, rng)}",
                      lambda: f"{imp} {_vol(x, rng)} {_reagent(g, rng)} to {ref(v)}"]
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
            shapes = [lambda: f"{imp} {_vol(x, rng)} from {ref(a)} into {ref(b)}",
                      lambda: f"{_vol(x, rng)} should be {pp} from {ref(a)} to {ref(b)}",
                      lambda: f"take {_vol(x, rng)} out of {ref(a)} and add it to {ref(b, False)}",
                      lambda: f"fill {ref(b)} with {_vol(x, rng)} taken from {ref(a)}",
                      lambda: f"add {_vol(x, rng)} from {ref(a)} to {ref(b)}"]
        case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
            sp = f" at {_rpm(rpm, rng)}" if rpm != 250.0 or rng.random() < 0.2 else ""
            shapes = [lambda: f"{imp} {ref(v)} for {_time(t, rng)}{sp}",
                      lambda: f"{ref(v)} should be {pp}{sp} for {_time(t, rng)}",
                      lambda: f"as for {ref(v, False)}, {imp} it{sp} for {_time(t, rng)}",
                      lambda: f"run the stirrer under {ref(v)}{sp} for {_time(t, rng)}",
                      lambda: f"for {_time(t, rng)}, {imp} {ref(v)}{sp}"]
        case HeatChill(vessel=v, temp_c=c, time_s=t):
            if c >= 25 or c < 20:
                hi, hpp = rng.choice(_HOT if c >= 25 else _COLD)
                shapes = [lambda: f"{hi} {ref(v)} to {_temp(c, rng)} and leave it there for {_time(t, rng)}",
                          lambda: f"{ref(v)} is to be {hpp} to {_temp(c, rng)} for {_time(t, rng)}"]
            else:
                shapes = []
            shapes += [lambda: f"{imp} {ref(v)} at {_temp(c, rng)} for {_time(t, rng)}",
                       lambda: f"{ref(v)} should be {pp} at {_temp(c, rng)} for {_time(t, rng)}",
                       lambda: f"for {_time(t, rng)}, {imp} {ref(v)} at {_temp(c, rng)}",
                       lambda: f"set {ref(v)} to {_temp(c, rng)} for {_time(t, rng)}"]
        case CleanVessel(vessel=v, solvent=sol):
            w = "" if sol is None else f" {rng.choice(('with', 'using'))} {_reagent(sol, rng)}"
            shapes = [lambda: f"{imp} {ref(v)}{w}",
                      lambda: f"{ref(v)} should be {pp}{w}",
                      lambda: f"have {ref(v)} {pp}{w}",
                      lambda: f"get {ref(v)} clean{w}",
                      lambda: f"{ref(v)} needs a good {rng.choice(('flush', 'wash', 'clean'))}{w}"]
        case Move(object=o, place=p):
            at = "on" if p in ("stirrer", "scale") else "in"
            prep = at if imp in ("park", "put") else "onto" if at == "on" else rng.choice(("to", "into"))
            shapes = [lambda: f"{imp} {ref(o)} {prep} {_place(p, rng)}",
                      lambda: f"{ref(o)} is to be {pp} {prep} {_place(p, rng)}",
                      lambda: f"{ref(o)} belongs {at} {_place(p, rng)}",
                      lambda: f"pick {ref(o)} up and set it down {at} {_place(p, rng)}"]
        case _:
            raise AssertionError(s)
    text = rng.choice(shapes)()
    ref.done(s)
    if rng.random() < 0.15:
        why = rng.choice(_PURPOSE[op])
        text = f"{why}, {text}" if rng.random() < 0.5 and not why.startswith("so") else f"{text} {why}"
    return text


def passive_realise(steps: list[Step], rng: random.Random) -> str:
    """Instruction text for ``steps``: a joined sentence, a numbered list, or reversed order."""
    ref = _Refs(rng, steps)
    r = rng.random()
    if len(steps) >= 2 and r < 0.25:
        # reversed: the later step is written first, then "but before that" the earlier one
        head = [_clause(s, ref, rng) for s in steps[:-2]]
        late = _clause(steps[-1], ref, rng)
        early = _clause(steps[-2], ref, rng)
        # with three steps, "first" would mean the first of all: only "before that" after a full stop
        but = rng.choice(("but before that", "but first", "though before that") if not head else ("but before that",))
        text = "".join(f"{h}. Then " for h in head) + f"{late}, {but}, {early}"
    elif len(steps) >= 2 and r < 0.45:
        style = rng.choice(("{i}) ", "{i}. ", "({i}) ", "step {i}: "))
        text = " ".join(style.format(i=i + 1) + _clause(s, ref, rng) + ";" for i, s in enumerate(steps))[:-1]
    else:
        parts = [_clause(s, ref, rng) for s in steps]
        if len(parts) == 3 and rng.random() < 0.3:
            text = f"first, {parts[0]}, then {parts[1]}, and finally {parts[2]}"
        else:
            text = parts[0]
            for p in parts[1:]:
                text += rng.choice(_JOINS) + p
        if text.split()[0] in _IMPERATIVE:
            text = rng.choice(_OPENERS) + text
    text = text[0].upper() + text[1:]
    return text + rng.choice((".", ".", "", " please.", ", thanks."))


def passive_pairs(seed: int, n: int) -> list[XdlPair]:
    """``n`` samples, deterministic in ``seed`` (own seed stream ``xdl/dev2/{seed}``); recorded as ``heldout``."""
    return draw_pairs(random.Random(f"xdl/dev2/{seed}"), n, passive_realise, "heldout")
