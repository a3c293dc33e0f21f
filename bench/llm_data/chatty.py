"""The ``chatty`` development split: a chemist's chatty, indirect, conversational phrasing.

Written without reading the parser. Ground truth comes from ``templates.draw_pairs`` (the same step mix as every
split); a third of the Stir and HeatChill times are stretched to whole or half minutes, so that equivalences
("90 seconds, i.e. a minute and a half") occur. The wording is this module's own: requests embedded in
explanations ("I need flask_B stirred, say 300 rpm, ..."), hedges and fillers ("basically", "if you could",
"go ahead and"), negated alternatives ("not beaker_C, beaker_A"), self-corrections of a number ("5, sorry,
6 mL"), goal-state sentences ("flask_B should end up with 10 mL of ethanol from beaker_A"), back references
("it", "that one", "the same vessel", "the former", "the latter") and mixed US/UK spellings. Every sentence
names every value exactly (a correction's last value is the one meant) and every object by its id once.

    pairs = chatty_pairs(seed=0, n=100)
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

import msgspec

from bench.llm_data.templates import LETTERS, XdlPair, draw_pairs
from schemas.llm import DEFAULT_STIR_SPEED_RPM, Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number

_SMALL = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven",
          "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen", "nineteen", "twenty")
_REAGENT = {"water": ("water", "DI water", "deionised water", "deionized water"), "ethanol": ("ethanol", "EtOH"),
            "methanol": ("methanol", "MeOH"), "acetone": ("acetone",), "brine": ("brine", "saturated brine"),
            "toluene": ("toluene",), "hexane": ("hexane", "hexanes"), "buffer": ("buffer", "the buffer")}
_SOLVENT = {"water": ("water", "some water", "DI water"), "ethanol": ("ethanol", "a bit of ethanol"),
            "acetone": ("acetone", "a splash of acetone")}
_HEDGE = ("", "", "", "basically ", "just ", "if you could, ", "go ahead and ", "maybe ", "please ", "kindly ")
_WANT = ("I need you to ", "what I'd like is for you to ", "could you ", "would you ", "can you ", "I want you to ",
         "it would be great if you could ", "the plan is to ", "you'll want to ", "")
_OPEN = ("", "", "", "So, ", "Okay so ", "Hey - ", "Right, ", "Alright, here's the deal: ", "Quick favour: ",
         "Quick favor: ", "Hmm, let me think... ", "For this run, ")
_CLOSE = ("", "", "", " Thanks!", " Cheers!", " That's all.", " Thanks so much.", " Appreciate it.")
_JOIN = (", and then ", ". Then ", ". After that, ", ", and once that's done, ", ". When that's finished, ",
         "; next up, ", ". Oh, and then ", " - then ", ", after which ", ". Next, ")


def _digits_or_words(x: float, rng: random.Random, p_words: float = 0.12) -> str:
    """Digits, or (with probability ``p_words``) a word for a whole number up to twenty."""
    if x == int(x) and int(x) <= 20 and rng.random() < p_words:
        return _SMALL[int(x)]
    return format_number(x)


def _wrong(x: float, rng: random.Random) -> float:
    """A nearby different value for a self-correction."""
    return max(1.0, x + rng.choice((-2.0, -1.0, 1.0, 2.0))) if x > 2 else x + rng.choice((1.0, 2.0))


def volume(v: float, rng: random.Random) -> str:
    """An exact volume, possibly hedged ("roughly 5 - well, exactly 5 mL") or self-corrected ("4, sorry, 5 mL")."""
    unit = rng.choice(("mL", "mL", "ml", "millilitres", "milliliters", "mls", "cc"))
    num = _digits_or_words(v, rng)
    r = rng.random()
    if r < 0.12:
        w = format_number(_wrong(v, rng))
        form = rng.choice(("{w}, sorry, {n} {u}", "{w} - no wait, {n} {u}", "{w} {u}, actually make that {n} {u}",
                           "{w}... no, {n} {u}", "{w} {u} (correction: {n} {u})"))
        return form.format(w=w, n=num, u=unit)
    if r < 0.2:
        return rng.choice((f"exactly {num} {unit}", f"about - no, exactly - {num} {unit}",
                           f"precisely {num} {unit}", f"a total of {num} {unit}"))
    return f"{num} {unit}"


def _minutes(t: float) -> str:
    return {30: "half a minute", 60: "a minute", 90: "a minute and a half", 120: "two minutes",
            150: "two and a half minutes", 180: "three minutes", 300: "five minutes", 600: "ten minutes",
            900: "a quarter of an hour", 1800: "half an hour"}.get(int(t), f"{format_number(t / 60)} minutes")


def duration(t: float, rng: random.Random) -> str:
    """An exact duration, sometimes stated twice ("90 seconds, i.e. a minute and a half")."""
    secs = f"{_digits_or_words(t, rng)} {rng.choice(('seconds', 'secs', 's', 'sec'))}"
    if t % 30 == 0 and t >= 30 and rng.random() < 0.6:
        mins = _minutes(t)
        return rng.choice((f"{secs}, i.e. {mins}", f"{mins} ({format_number(t)} s)", f"{mins}, so {secs}",
                           f"about {mins} - exactly {format_number(t)} s", f"{mins}", f"{secs} (that's {mins})"))
    if rng.random() < 0.15:
        w = format_number(_wrong(t, rng))
        return rng.choice((f"{w}, sorry, {secs}", f"{w} s - no, {secs}"))
    return secs


def temperature(c: float, rng: random.Random) -> str:
    """An exact temperature in Celsius spellings, sometimes with a gloss ("ice-cold, so 0 °C")."""
    num = format_number(c)
    text = num + rng.choice(("°C", " °C", " °C", " degrees C", " degrees Celsius", " degrees centigrade", " deg C",
                             "C"))
    if rng.random() < 0.1:
        w = format_number(_wrong(c, rng))
        return rng.choice((f"{w}, sorry, {text}", f"{w} - scratch that - {text}"))
    gloss = {0: "ice-cold", 4: "fridge temperature", 20: "room temperature", 37: "body temperature"}.get(int(c))
    if gloss and c == int(c) and rng.random() < 0.5:
        return rng.choice((f"{gloss}, so {text}", f"{text} ({gloss})"))
    return text


def speed(rpm: float, rng: random.Random) -> str:
    """An exact stirring speed."""
    return f"{format_number(rpm)} {rng.choice(('rpm', 'rpm', 'RPM', 'revs per minute', 'rev/min'))}"


def place(p: str, rng: random.Random) -> str:
    """A station ("the stir plate") or a grid cell ("spot G4", "cell 4")."""
    if p == "stirrer":
        return rng.choice(("the stirrer", "the stir plate", "the stirring plate", "the magnetic stirrer"))
    if p == "scale":
        return rng.choice(("the scale", "the balance", "the scales"))
    n = int(p[1:])
    return rng.choice((p, f"spot {p}", f"cell {p}", f"grid cell {n}", f"slot {p}", f"position {p}", f"cell {n}"))


@dataclass
class _Refs:
    """First mentions name the id; later ones may be "it", "that one", "the same X", "the former/latter"."""

    rng: random.Random
    shared: set[str]  # kinds with two ids in the protocol: "the box" would be ambiguous
    seen: set[str] = field(default_factory=set)
    prev: list[str] = field(default_factory=list)  # objects of the clause before, in order of mention
    now: list[str] = field(default_factory=list)

    def __call__(self, oid: str, pronoun: bool = True) -> str:
        first = not self.now  # "it"/"that one" only before a second object of the clause is named
        self.now.append(oid)
        kind, letter = oid.rsplit("_", 1)
        r = self.rng.random()
        if oid in self.seen and kind not in self.shared:
            if len(self.prev) == 2 and oid in self.prev and r < 0.4:
                return "the former" if oid == self.prev[0] else "the latter"
            if self.prev == [oid] and first and r < 0.7:
                return self.rng.choice(("it", "that one", "the same one", f"the same {kind}", "the same vessel")
                                       if pronoun else ("that one", f"the same {kind}", "the same vessel"))
            if r < 0.85:
                return self.rng.choice((f"the {kind}", f"that {kind}", f"the {kind} from before"))
        self.seen.add(oid)
        name = self.rng.choice((oid, oid, f"{kind} {letter}", f"{kind.capitalize()} {letter}", f"{kind}-{letter}"))
        if self.rng.random() < 0.12:
            other = self.rng.choice([x for x in LETTERS if x != letter])
            decoy = name[:-1] + other
            return self.rng.choice((f"{name} (not {decoy})", f"{name} (not {decoy}!)", f"{name} rather than {decoy}",
                                    f"{name} - not {decoy} -"))
        return name

    def next_clause(self) -> None:
        self.prev, self.now = self.now, []


def _clause(s: Step, refs: _Refs, rng: random.Random) -> str:
    """One conversational request for ``s``: an imperative, an embedded wish or a goal state."""
    hedge, want = rng.choice(_HEDGE), rng.choice(_WANT)
    forms: tuple[str, ...]
    if want and hedge == "if you could, ":
        hedge = ""
    r = rng.random()
    if isinstance(s, Add):
        q, rg, v = volume(s.volume_ml, rng), rng.choice(_REAGENT[s.reagent]), refs(s.vessel)
        forms = (f"{want}{hedge}add {q} of {rg} to {v}", f"{want}{hedge}put {q} of {rg} into {v}",
                 f"{want}{hedge}top {v} up with {q} of {rg}", f"{v} should end up with {q} of {rg} in it",
                 f"I'd like {q} of {rg} in {v}", f"{v} needs {q} of {rg} added",
                 f"{want}{hedge}squirt {q} of {rg} into {v}", f"we're adding {q} of {rg} to {v}")
    elif isinstance(s, Transfer):
        q = volume(s.volume_ml, rng)
        if r < 0.2:  # goal state: the receiver is named first
            dst, src = refs(s.to_vessel), refs(s.from_vessel)
            forms = (f"{dst} should end up with {q} from {src}", f"{dst} needs {q} from {src}")
        elif r < 0.3:
            src, dst = refs(s.from_vessel), refs(s.to_vessel)
            forms = (f"I want {q} of what's in {src} to go into {dst}",)
        else:
            src, dst = refs(s.from_vessel), refs(s.to_vessel)
            forms = (f"{want}{hedge}transfer {q} from {src} to {dst}", f"{want}{hedge}pour {q} out of {src} into {dst}",
                     f"{want}{hedge}move {q} of the liquid in {src} over to {dst}",
                     f"{want}{hedge}take {q} from {src} and put it in {dst}")
    elif isinstance(s, Stir):
        v, t = refs(s.vessel), duration(s.time_s, rng)
        has = s.stir_speed_rpm != DEFAULT_STIR_SPEED_RPM or rng.random() < 0.15
        sp = speed(s.stir_speed_rpm, rng)
        tail = rng.choice((f"at {sp} for {t}", f"for {t} at {sp}", f"- say {sp} - for {t}",
                           f"for {t}, spinning at {sp}")) if has else f"for {t}"
        forms = (f"{want}{hedge}stir {v} {tail}", f"I need {v} stirred {tail}", f"{v} should be stirred {tail}",
                 f"{want}{hedge}give {v} a stir {tail}", f"{want}{hedge}mix {v} {tail}",
                 f"{v} has to be stirred {tail}", f"let {v} stir {tail}")
    elif isinstance(s, HeatChill):
        v, t, c = refs(s.vessel), duration(s.time_s, rng), temperature(s.temp_c, rng)
        verb = "heat" if s.temp_c > 25 else "cool" if s.temp_c < 18 else "bring"
        forms = (f"{want}{hedge}{verb} {v} to {c} for {t}", f"{want}{hedge}keep {v} at {c} for {t}",
                 f"{v} should sit at {c} for {t}", f"I need {v} held at {c} for {t}",
                 f"{want}{hedge}{verb} {v} to {c} and hold it there for {t}",
                 f"{v} has to be at {c} for {t}", f"{want}{hedge}get {v} to {c} for {t}")
    elif isinstance(s, CleanVessel):
        v = refs(s.vessel)
        sv = "" if s.solvent is None else rng.choice(
            (" with {x}", " using {x}", " (use {x})", " out with {x}")).format(x=rng.choice(_SOLVENT[s.solvent]))
        forms = (f"{want}{hedge}clean {v}{sv}", f"{want}{hedge}rinse {v}{sv}", f"{v} should be cleaned{sv}",
                 f"I need {v} cleaned{sv}", f"{want}{hedge}give {v} a wash{sv}", f"{v} needs a good clean{sv}")
    else:
        assert isinstance(s, Move)
        o, p = refs(s.object), place(s.place, rng)
        station = s.place in ("stirrer", "scale")
        on = "onto" if station else rng.choice(("in", "to", "into"))
        at = "on" if station else "in"
        forms = (f"{want}{hedge}move {o} {on} {p}", f"{want}{hedge}put {o} {on} {p}", f"{o} should end up {at} {p}",
                 f"{want}{hedge}stick {o} {on} {p}", f"I'd like {o} {on} {p}", f"{want}{hedge}take {o} over to {p}",
                 f"{o} goes {on} {p}", f"{o} belongs {at} {p}")
    return rng.choice(forms).strip()


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def chatty_realise(steps: list[Step], rng: random.Random) -> str:
    """One chatty instruction for ``steps``: clauses joined by conversational connectives, with asides."""
    kinds = [i.rsplit("_", 1)[0] for i in {getattr(s, a) for s in steps
                                             for a in ("vessel", "from_vessel", "to_vessel", "object") if hasattr(s, a)}]
    refs = _Refs(rng, {k for k in kinds if kinds.count(k) > 1})
    parts: list[str] = []
    for k, s in enumerate(steps):
        text = _clause(s, refs, rng)
        refs.next_clause()
        if k == 0:
            opening = rng.choice(_OPEN)
            if len(steps) > 1 and rng.random() < 0.3:
                opening += rng.choice(("first, ", "to start, ", "first things first, "))
            parts.append(opening + text if opening else _cap(text))
        else:
            sep = rng.choice(_JOIN)
            if k == len(steps) - 1 and len(steps) > 1 and rng.random() < 0.3:
                sep = rng.choice((". Finally, ", ", and lastly ", ". And to finish, "))
            parts.append(sep + (_cap(text) if sep.endswith(". ") else text))
    body = "".join(parts)
    return _cap(body) + ("" if body.endswith((".", "-")) else ".") + rng.choice(_CLOSE)


def _stretch(s: Step, rng: random.Random) -> Step:
    """A third of Stir/HeatChill times become whole or half minutes (at most 15 min)."""
    if isinstance(s, Stir | HeatChill) and rng.random() < 0.33:
        return msgspec.structs.replace(s, time_s=min(900.0, s.time_s * rng.choice((30.0, 60.0))))
    return s


def chatty_pairs(seed: int, n: int) -> list[XdlPair]:
    """``n`` feasible samples worded in this split's style, deterministic in ``seed`` (stream ``xdl/dev5/{seed}``)."""
    rng = random.Random(f"xdl/dev5/{seed}")
    out: list[XdlPair] = []
    for p in draw_pairs(rng, n, lambda steps, r: "", "heldout"):
        steps = [_stretch(s, rng) for s in p.steps]
        out.append(XdlPair(chatty_realise(steps, rng), p.inventory, tuple(steps), "heldout"))
    return out
