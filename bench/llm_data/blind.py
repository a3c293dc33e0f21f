"""The "blind" NL -> XDL test split (issue #6): sentences written without reading the parser.

Ground truth comes from the same sampler as every other split (``templates.draw_pairs``); only the wording
is new. The wording was written from the XDL schema alone, without opening the parser, its normaliser,
its embeddings, the "indirect" split or the lexicons of ``templates.py``, and nothing is tuned on it. Every
sentence carries every attribute value exactly (a chemist could write the XDL from it): volumes in mL
spellings or, for at most 2 mL, in µL; times in seconds or a fraction of a minute; a Stir without a speed
means the default speed. A pronoun or "the same <kind>" only ever names the previous step's object, and
each object id is written out at least once per sentence.

    from bench.llm_data.blind import blind_pairs
    pairs = blind_pairs(seed=0, n=100)
"""

from __future__ import annotations

import random

from bench.llm_data.templates import Split, XdlPair, draw_pairs
from schemas.llm import DEFAULT_STIR_SPEED_RPM, Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number

BLIND: Split = "blind"

_SMALL = ("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen "
          "sixteen seventeen eighteen nineteen").split()
_TENS = {2: "twenty", 3: "thirty", 4: "forty", 5: "fifty", 6: "sixty", 7: "seventy", 8: "eighty", 9: "ninety"}
_REAGENT = {"ethanol": ("ethanol", "EtOH"), "methanol": ("methanol", "MeOH"), "brine": ("brine", "sat. brine"),
            "buffer": ("buffer", "buffer solution")}
_GRID = ("{g}", "cell {g}", "grid cell {n}", "position {g}", "slot {n}", "square {n}")
_STATION = {"stirrer": ("the stirrer", "the stirring plate", "the magnetic stirrer"),
            "scale": ("the scale", "the balance", "the weighing scale")}


def _spelled_out(n: int) -> str:
    """English words for 0 <= n < 100: 37 -> "thirty-seven"."""
    if n < 20:
        return _SMALL[n]
    tens, ones = divmod(n, 10)
    return _TENS[tens] + ("" if ones == 0 else "-" + _SMALL[ones])


def _digits_or_words(x: float, rng: random.Random, p_words: float = 0.15) -> tuple[str, bool]:
    """(text, written as words) for a value: digits mostly, words now and then."""
    if rng.random() < p_words and 0 <= x < 100:
        if x == int(x):
            return _spelled_out(int(x)), True
        if x * 2 == int(x * 2) and x > 1:
            return f"{_spelled_out(int(x))} and a half", True
    return format_number(x), False


def _vol(v: float, rng: random.Random) -> str:
    if v <= 2 and rng.random() < 0.35:
        return f"{format_number(v * 1000)} {rng.choice(('µL', 'uL', 'microlitres'))}"
    n, words = _digits_or_words(v, rng)
    unit = rng.choice(("mL", "mL", "ml", "millilitres", "milliliters", "cc", "mls"))
    tight = not words and unit in ("mL", "ml") and rng.random() < 0.3
    return n + ("" if tight else " ") + unit


def _time(t: float, rng: random.Random) -> str:
    if t == 30 and rng.random() < 0.35:
        return rng.choice(("half a minute", "0.5 min", "half a min"))
    if t == 15 and rng.random() < 0.25:
        return "a quarter of a minute"
    n, words = _digits_or_words(t, rng)
    unit = rng.choice(("seconds", "seconds", "secs") if words else ("s", "s", "sec", "secs", "seconds"))
    if t == 1 and unit in ("secs", "seconds"):
        unit = unit[:-1]
    return f"{n}{'' if unit == 's' and rng.random() < 0.3 else ' '}{unit}"


def _temp(c: float, rng: random.Random) -> str:
    n, words = _digits_or_words(c, rng, 0.1)
    if words:
        return f"{n} {rng.choice(('degrees', 'degrees C', 'degrees Celsius'))}"
    return n + rng.choice((" °C", "°C", " degrees C", " deg C", " degrees Celsius", " C", "℃"))


def _speed(r: float, rng: random.Random) -> str:
    return format_number(r) + rng.choice((" rpm", " RPM", "rpm", " rev/min", " revolutions per minute"))


def _place(p: str, rng: random.Random) -> str:
    if p in _STATION:
        return rng.choice(_STATION[p])
    return rng.choice(_GRID).format(g=p, n=p[1:])


def _solvent_np(sol: str) -> str:
    """ "an ethanol rinse", "a water rinse": the article the solvent needs."""
    return ("an " if sol[0] in "aeiou" else "a ") + sol


class _Ref:
    """How a step names an object: its id, or (for the previous step's focus) a pronoun or "the same flask"."""

    def __init__(self, rng: random.Random, prev: str | None, single: bool, allow: bool) -> None:
        self.rng, self.prev, self.single, self.allow = rng, prev, single, allow

    def __call__(self, oid: str) -> str:
        rng, kind = self.rng, oid.rsplit("_", 1)[0]
        if self.allow and oid == self.prev and rng.random() < 0.6:
            # "it" only after a one-object step; after a Transfer, "it" could mean either vessel
            forms = ("it", f"the same {kind}", f"that {kind}") if self.single else (f"the same {kind}", f"that {kind}")
            return rng.choice(forms)
        return oid.replace("_", " ") if rng.random() < 0.1 else oid


def _clause(s: Step, ref: _Ref, rng: random.Random) -> tuple[str, bool]:
    """(clause, takes an opener?): passive, declarative and fronted clauses cannot follow "Could you"."""
    opts: list[tuple[str, bool]]
    if isinstance(s, Add):
        x, v, r = ref(s.vessel), _vol(s.volume_ml, rng), rng.choice(_REAGENT.get(s.reagent, (s.reagent,)))
        opts = [(f"charge {x} with {v} of {r}", True), (f"dispense {v} of {r} into {x}", True),
                (f"pipette {v} {r} into {x}", True), (f"introduce {v} of {r} to {x}", True),
                (f"squirt {v} of {r} into {x}", True), (f"into {x}, dispense {v} of {r}", False),
                (f"{x} gets {v} of {r}", False), (f"{v} of {r} should be dispensed into {x}", False),
                (f"{v} of {r} goes into {x}", False)]
    elif isinstance(s, Transfer):
        f, t, v = ref(s.from_vessel), ref(s.to_vessel), _vol(s.volume_ml, rng)
        opts = [(f"decant {v} from {f} into {t}", True), (f"siphon {v} out of {f} into {t}", True),
                (f"draw {v} out of {f} and dispense that into {t}", True),
                (f"send {v} of the contents of {f} over to {t}", True), (f"syringe {v} from {f} across to {t}", True),
                (f"from {f}, decant {v} into {t}", False), (f"{t} receives {v} from {f}", False),
                (f"{v} should be taken from {f} and emptied into {t}", False)]
    elif isinstance(s, Stir):
        x, tm = ref(s.vessel), _time(s.time_s, rng)
        # an omitted speed means the default one, so the default is never spelled out
        sp = "" if s.stir_speed_rpm == DEFAULT_STIR_SPEED_RPM else " at " + _speed(s.stir_speed_rpm, rng)
        opts = [(f"agitate {x} for {tm}{sp}", True), (f"agitate {x}{sp} for {tm}", True),
                (f"give {x} a spin{sp} for {tm}", True), (f"keep {x} mixing{sp} for {tm}", True),
                (f"let {x} spin{sp} for {tm}", True), (f"{x} should be stirred{sp} for {tm}", False),
                (f"{x} should be stirred for {tm}{sp}", False), (f"{x} needs {tm} of agitation{sp}", False)]
    elif isinstance(s, HeatChill):
        x, c, tm = ref(s.vessel), _temp(s.temp_c, rng), _time(s.time_s, rng)
        opts = [(f"hold {x} at {c} for {tm}", True), (f"thermostat {x} at {c} for {tm}", True),
                (f"keep {x} at {c} for {tm}", True), (f"incubate {x} at {c} for {tm}", True),
                (f"let {x} sit at {c} for {tm}", True), (f"for {tm}, hold {x} at {c}", False),
                (f"{x} should be held at {c} for {tm}", False), (f"{x} needs {tm} at {c}", False)]
        if s.temp_c >= 30:
            opts += [(f"warm {x} to {c} and hold it there for {tm}", True), (f"bring {x} up to {c} for {tm}", True)]
        elif s.temp_c <= 15:
            opts += [(f"cool {x} down to {c} for {tm}", True),
                     (f"bring {x} down to {c} and leave it for {tm}", True)]
    elif isinstance(s, CleanVessel):
        x = ref(s.vessel)
        if s.solvent is None:
            opts = [(f"rinse {x} out", True), (f"wash {x} out", True), (f"give {x} a rinse", True),
                    (f"empty and rinse {x}", True), (f"{x} should be emptied and washed", False)]
        else:
            w = s.solvent
            opts = [(f"rinse {x} out with {w}", True), (f"wash {x} using {w}", True),
                    (f"give {x} {_solvent_np(w)} rinse", True), (f"flush {x} with {w}", True),
                    (f"empty {x} and rinse it with {w}", True), (f"{x} should be washed out with {w}", False)]
    else:
        x, p = ref(s.object), _place(s.place, rng)
        opts = [(f"relocate {x} to {p}", True), (f"shift {x} over to {p}", True), (f"carry {x} to {p}", True),
                (f"set {x} down on {p}", True), (f"take {x} over to {p}", True), (f"park {x} on {p}", True),
                (f"pop {x} onto {p}", True), (f"{x} should be moved to {p}", False), (f"{x} goes to {p}", False)]
    return rng.choice(opts)


def _focus(s: Step) -> str:
    return s.to_vessel if isinstance(s, Transfer) else s.object if isinstance(s, Move) else s.vessel


def _cap(s: str) -> str:
    """Upper-case the first letter unless the text starts with an object id (beaker_A stays as typed)."""
    first = s.split(" ", 1)[0]
    return s if "_" in first or not s else s[0].upper() + s[1:]


def blind_realise(steps: list[Step], rng: random.Random) -> str:
    """One sentence for ``steps``, in the order they run unless the "but before that" form reverses two."""
    reverse = len(steps) == 2 and rng.random() < 0.15
    clauses: list[tuple[str, bool]] = []
    for i, s in enumerate(steps):
        prev = steps[i - 1] if i else None
        ref = _Ref(rng, _focus(prev) if prev else None, not isinstance(prev, Transfer), not reverse)
        clauses.append(_clause(s, ref, rng))
    texts = [c for c, _ in clauses]
    if reverse:
        glue = rng.choice((", but before that, ", ", but first ", ". Before doing that, ", ". Prior to that, "))
        return _cap(texts[1]) + glue + texts[0] + rng.choice((".", "", "!"))
    style = rng.random() if len(steps) > 1 else 1.0
    if style < 0.25:
        fmt = rng.choice(("{i}) {c}", "{i}. {c}", "Step {i}: {c}"))
        sep = rng.choice((" ", "; ", "\n"))
        return sep.join(fmt.format(i=i + 1, c=_cap(c)) for i, c in enumerate(texts))
    if style < 0.4:
        body = "First, " + texts[0]
    else:
        opener = "" if not clauses[0][1] else rng.choice(("", "", "", "Please ", "Could you ", "Can you please ",
                                                          "Hi, could you ", "I'd like you to ", "Kindly "))
        body = opener + (texts[0] if opener else _cap(texts[0]))
        if "you" in opener and "like" not in opener:
            return _join(body, texts[1:], rng, question=True) + "?"
    return _join(body, texts[1:], rng, question=False) + rng.choice((".", ".", "", ", thanks.", ". Thanks!", ". Cheers"))


def _join(body: str, rest: list[str], rng: random.Random, question: bool) -> str:
    """``body`` followed by the later clauses and their connectives (a question keeps to one sentence)."""
    for k, c in enumerate(rest):
        if k == len(rest) - 1 and k > 0 and rng.random() < 0.6:
            seps = [", and finally ", ", and to finish, "] + ([] if question else [". Finally, "])
        else:
            seps = [", then ", ", and then ", "; after that, ", ", and once done, ", ", afterwards "]
            seps += [] if question else [". After that, ", ". Next, ", ". Once that's done, "]
        body += rng.choice(seps) + c
    return body


def blind_pairs(seed: int, n: int) -> list[XdlPair]:
    """``n`` blind test samples, deterministic in ``seed`` (a seed stream of its own)."""
    return draw_pairs(random.Random(f"xdl/blind/{seed}"), n, blind_realise, BLIND)
