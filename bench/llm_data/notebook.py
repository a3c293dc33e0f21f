"""The ``notebook`` development split: a chemist's lab-notebook phrasing, written without reading the parser.

Ground truth comes from ``templates.draw_pairs`` (the same step mix as every split); a third of the Stir and
HeatChill times are then stretched to whole or half minutes (30 s .. 30 min), so that "1.5 min", "90 seconds"
and "a minute and a half" occur. The wording is this module's own: long chatty sentences with asides,
object-first notebook lines ("flask B: 5 mL EtOH"), arrows, passive voice, purpose clauses, reversed order
("..., but before that, ..."), numbered and newline lists, pronouns, number words, British spellings, many unit
spellings, reagent abbreviations, station names ("the balance") and grid cells ("slot G9", "cell nine").
Every sentence names every value exactly and every object by its id at least once.

The parser is tuned on its seeds 0-3; seeds 4-5 are not tuned on.

    pairs = notebook_pairs(seed=0, n=100)
"""

from __future__ import annotations

import random
import re
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec

from bench.llm_data.templates import XdlPair, draw_pairs
from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number

# (imperative, gerund, past participle, active pattern, passive pattern); {verb}/{pp} are the verb's forms,
# {be} a passive auxiliary. Patterns with no gerund use (None) are only used as main clauses.
_Entry = tuple[str, str | None, str, str, str]
_ADD: tuple[_Entry, ...] = (
    ("add", "adding", "added", "{verb} {q} of {r} to {v}", "{q} of {r} {be} {pp} to {v}"),
    ("dispense", "dispensing", "dispensed", "{verb} {q} {r} into {v}", "{q} {r} {be} {pp} into {v}"),
    ("charge", "charging", "charged", "{verb} {v} with {q} of {r}", "{v} {be} {pp} with {q} of {r}"),
    ("dose", "dosing", "dosed", "{verb} {v} with {q} {r}", "{v} {be} {pp} with {q} {r}"),
    ("top up", "topping up", "topped up", "{verb} {v} with {q} of {r}", "{v} {be} {pp} with {q} of {r}"),
    ("syringe", "syringing", "syringed", "{verb} {q} of {r} into {v}", "{q} of {r} {be} {pp} into {v}"),
    ("introduce", "introducing", "introduced", "{verb} {q} of {r} into {v}", "{q} of {r} {be} {pp} into {v}"),
    ("measure", "measuring", "measured", "{verb} {q} of {r} into {v}", "{q} of {r} {be} {pp} into {v}"),
    ("put", "putting", "put", "{verb} {q} of {r} into {v}", "{q} of {r} {be} {pp} into {v}"),
    ("dilute", "diluting", "diluted", "{verb} {v} with {q} of {r}", "{v} {be} {pp} with {q} of {r}"),
    ("spike", "spiking", "spiked", "{verb} {v} with {q} of {r}", "{v} {be} {pp} with {q} of {r}"),
)
_TRANSFER: tuple[_Entry, ...] = (
    ("transfer", "transferring", "transferred", "{verb} {q} from {src} to {dst}", "{q} {be} {pp} from {src} to {dst}"),
    ("pour", "pouring", "poured", "{verb} {q} of the contents of {src} into {dst}",
     "{q} of {src} {be} {pp} into {dst}"),
    ("decant", "decanting", "decanted", "{verb} {q} from {src} into {dst}", "{q} {be} {pp} from {src} into {dst}"),
    ("pipette", "pipetting", "pipetted", "{verb} {q} out of {src} into {dst}", "{q} {be} {pp} from {src} into {dst}"),
    ("syringe", "syringing", "syringed", "{verb} {q} across from {src} to {dst}", "{q} {be} {pp} from {src} to {dst}"),
    ("cannulate", "cannulating", "cannulated", "{verb} {q} from {src} into {dst}", "{q} {be} {pp} from {src} into {dst}"),
    ("move", "moving", "moved", "{verb} {q} of liquid from {src} over to {dst}", "{q} {be} {pp} from {src} to {dst}"),
    ("tip", "tipping", "tipped", "{verb} {q} from {src} into {dst}", "{q} {be} {pp} from {src} into {dst}"),
    ("aliquot", "aliquoting", "aliquoted", "{verb} {q} of {src} into {dst}", "{q} of {src} {be} {pp} into {dst}"),
    ("withdraw", None, "withdrawn", "{verb} {q} from {src} and deliver it into {dst}",
     "{q} {be} {pp} from {src} and delivered into {dst}"),
    ("take", None, "taken", "{verb} {q} out of {src} and add it to {dst}", "{q} {be} {pp} out of {src} and added to {dst}"),
)
_STIR: tuple[_Entry, ...] = (
    ("stir", "stirring", "stirred", "{verb} {v} {sp}", "{v} {be} {pp} {sp}"),
    ("mix", "mixing", "mixed", "{verb} {v} {sp}", "{v} {be} {pp} {sp}"),
    ("agitate", "agitating", "agitated", "{verb} {v} {sp}", "{v} {be} {pp} {sp}"),
    ("swirl", "swirling", "swirled", "{verb} {v} {sp}", "{v} {be} {pp} {sp}"),
    ("homogenise", "homogenising", "homogenised", "{verb} {v} {sp}", "{v} {be} {pp} {sp}"),
    ("shake", "shaking", "shaken", "{verb} {v} {sp}", "{v} {be} {pp} {sp}"),
    ("set", None, "set", "{verb} {v} stirring {sp}", "{v} {be} {pp} stirring {sp}"),
    ("leave", None, "left", "{verb} {v} to stir {sp}", "{v} {be} {pp} to stir {sp}"),
    ("let", None, "let", "{verb} {v} stir {sp}", "{v} {be} allowed to stir {sp}"),
)
_HOT: tuple[_Entry, ...] = (
    ("heat", "heating", "heated", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("warm", "warming", "warmed", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("bring", "bringing", "brought", "{verb} {v} up {hc}", "{v} {be} {pp} up {hc}"),
)
_COLD: tuple[_Entry, ...] = (
    ("cool", "cooling", "cooled", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("chill", "chilling", "chilled", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("bring", "bringing", "brought", "{verb} {v} down {hc}", "{v} {be} {pp} down {hc}"),
)
_HOLD: tuple[_Entry, ...] = (
    ("hold", "holding", "held", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("keep", "keeping", "kept", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("incubate", "incubating", "incubated", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("thermostat", "thermostatting", "thermostatted", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("equilibrate", "equilibrating", "equilibrated", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
    ("maintain", "maintaining", "maintained", "{verb} {v} {hc}", "{v} {be} {pp} {hc}"),
)
_CLEAN: tuple[_Entry, ...] = (
    ("clean", "cleaning", "cleaned", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
    ("wash out", "washing out", "washed out", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
    ("rinse", "rinsing", "rinsed", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
    ("rinse out", "rinsing out", "rinsed out", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
    ("swill out", "swilling out", "swilled out", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
    ("scrub", "scrubbing", "scrubbed", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
    ("flush", "flushing", "flushed", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
    ("give", None, "given", "{verb} {v} a good rinse{sv}", "{v} {be} {pp} a good rinse{sv}"),
    ("empty and rinse", None, "emptied and rinsed", "{verb} {v}{sv}", "{v} {be} {pp}{sv}"),
)
_MOVE: tuple[_Entry, ...] = (
    ("move", "moving", "moved", "{verb} {o} {to} {p}", "{o} {be} {pp} {to} {p}"),
    ("put", "putting", "put", "{verb} {o} {on} {p}", "{o} {be} {pp} {on} {p}"),
    ("place", "placing", "placed", "{verb} {o} {on} {p}", "{o} {be} {pp} {on} {p}"),
    ("set", "setting", "set", "{verb} {o} down {on} {p}", "{o} {be} {pp} down {on} {p}"),
    ("bring", "bringing", "brought", "{verb} {o} {to} {p}", "{o} {be} {pp} {to} {p}"),
    ("take", "taking", "taken", "{verb} {o} {to} {p}", "{o} {be} {pp} {to} {p}"),
    ("carry", "carrying", "carried", "{verb} {o} {to} {p}", "{o} {be} {pp} {to} {p}"),
    ("shift", "shifting", "shifted", "{verb} {o} {to} {p}", "{o} {be} {pp} {to} {p}"),
    ("transport", "transporting", "transported", "{verb} {o} {to} {p}", "{o} {be} {pp} {to} {p}"),
    ("pop", "popping", "popped", "{verb} {o} {on} {p}", "{o} {be} {pp} {on} {p}"),
    ("park", "parking", "parked", "{verb} {o} {on} {p}", "{o} {be} {pp} {on} {p}"),
    ("transfer", "transferring", "transferred", "{verb} {o} {to} {p}", "{o} {be} {pp} {to} {p}"),
)
NOTEBOOK_VERBS: dict[str, tuple[_Entry, ...]] = {"Add": _ADD, "Transfer": _TRANSFER, "Stir": _STIR,
                                             "HeatChill": _HOT + _COLD + _HOLD, "CleanVessel": _CLEAN, "Move": _MOVE}

_BE = ("is", "should be", "is to be", "needs to be", "has to be")
_REAGENT = {"water": ("water", "water", "H2O"), "ethanol": ("ethanol", "EtOH", "EtOH"),
            "methanol": ("methanol", "MeOH"), "acetone": ("acetone", "acetone (HPLC grade)"),
            "brine": ("brine", "sat. brine"), "toluene": ("toluene", "PhMe"), "hexane": ("hexane", "n-hexane"),
            "buffer": ("buffer", "buffer solution")}
_SOLVENT = {"water": ("water", "H2O"), "ethanol": ("ethanol", "EtOH"), "acetone": ("acetone",)}
_ASIDE = ("(it is the one with the blue tag)", "(the one on the left)", "(already tared)", "(label facing out)",
          "(the one I prepared yesterday)", "(batch 7)", "(careful, it is fragile)", "(the clean one)")
_PURPOSE = {"Add": ("to dilute it", "so that the solid dissolves", "for the work-up"),
            "Transfer": ("to split the batch", "for analysis"),
            "Stir": ("so that everything dissolves", "to get it fully homogeneous"),
            "HeatChill": ("to get the solid back into solution", "so it is at a known temperature"),
            "CleanVessel": ("to get rid of any residue", "so it is ready for the next run"),
            "Move": ("to make room", "to keep it out of the way", "so it can be weighed")}
_OPEN = ("", "", "", "Right, so ", "OK - ", "Morning! For today's run: ", "Hi, ", "When you get a chance, ",
         "As per the SOP, ", "Quick one: ")
_CLOSE = ("", "", "", " Thanks!", " Cheers.", " Ta.", " Thanks a lot.")
_ONES = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve",
         "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen", "nineteen")
_TENS = ("", "", "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety")


def spelled_out(n: int) -> str:
    """English words for 0 <= n < 1000: 45 -> "forty-five", 300 -> "three hundred"."""
    if n < 20:
        return _ONES[n]
    if n < 100:
        return _TENS[n // 10] + ("" if n % 10 == 0 else "-" + _ONES[n % 10])
    rest = n % 100
    return _ONES[n // 100] + " hundred" + ("" if rest == 0 else " and " + spelled_out(rest))


def _number(x: float, rng: random.Random) -> str:
    """``x`` in digits, or (one time in eight) in words: 7.5 -> "seven and a half"."""
    if rng.random() < 0.125 and float(x * 2).is_integer() and 0 <= x < 1000:
        whole = int(x)
        return spelled_out(whole) + (" and a half" if x != whole else "")
    return format_number(x)


def volume(v: float, rng: random.Random) -> str:
    """An exact volume in one of many spellings (mL, ml, millilitres, cc, cm3, µL)."""
    if rng.random() < 0.1:
        return f"{format_number(v * 1000)} {rng.choice(('µL', 'uL', 'μl', 'microlitres'))}"
    unit = rng.choice(("mL", "mL", "ml", "ml", "millilitres", "milliliters", "cc", "cm3", "mls"))
    num = _number(v, rng)
    return num + ("" if unit in ("mL", "ml") and num[-1].isdigit() and rng.random() < 0.25 else " ") + unit


def duration(t: float, rng: random.Random) -> str:
    """An exact duration: seconds, minutes, mixed ("1 min 30 s") or words ("a minute and a half")."""
    num = _number(t, rng)
    forms = [f"{num} {rng.choice(('s', 's', 'sec', 'secs', 'seconds')) if num[-1].isdigit() else 'seconds'}"]
    if t >= 60 and t % 30 == 0:
        m = t / 60
        forms.append(f"{format_number(m)} {rng.choice(('min', 'mins', 'minutes'))}")
        forms.append({60: "a minute", 90: "a minute and a half", 120: "two minutes", 900: "a quarter of an hour",
                      1800: "half an hour"}.get(int(t), f"{_number(m, rng)} minutes"))
        if t % 60 == 30:
            forms.append(f"{int(m)} min 30 s")
    elif t == 30:
        forms += ["half a minute", "0.5 min"]
    return rng.choice(forms)


def temperature(c: float, rng: random.Random) -> str:
    """An exact temperature in °C spellings (°C, ºC, ℃, deg C, degrees, degrees Celsius) or, rarely, kelvin."""
    if rng.random() < 0.05:
        return f"{format_number(c + 273.15)} K"
    unit = rng.choice(("°C", "°C", "ºC", "℃", "deg C", "degC", "C", "degrees", "degrees Celsius", "degrees C",
                       "degrees centigrade"))
    num = _number(c, rng)
    if not num[-1].isdigit():
        unit = rng.choice(("degrees", "degrees Celsius", "°C"))
    return num + ("" if unit in ("°C", "℃", "C") and num[-1].isdigit() and rng.random() < 0.5 else " ") + unit


def speed(rpm: float, rng: random.Random) -> str:
    """An exact stirring speed: rpm, RPM, rev/min, r.p.m., revolutions per minute."""
    unit = rng.choice(("rpm", "rpm", "RPM", "rev/min", "r.p.m.", "revolutions per minute", "revs/min"))
    return f"{_number(rpm, rng)} {unit}"


def place(p: str, rng: random.Random) -> str:
    """A cell ("slot G9", "cell nine", "grid position 9") or a station ("the balance", "the stirrer plate")."""
    if p == "stirrer":
        return rng.choice(("the stirrer", "the stirrer plate", "the stir plate", "the magnetic stirrer"))
    if p == "scale":
        return rng.choice(("the scale", "the balance", "the scales", "the weighing balance", "the analytical balance"))
    n = int(p[1:])
    return rng.choice((p, f"cell {n}", f"cell {p}", f"slot {p}", f"grid cell {n}", f"position {n}",
                       f"grid position {p}", f"cell {spelled_out(n)}", p.lower(), f"square {p}"))


@dataclass
class _Refs:
    """Who was mentioned, and the single object of the clause before (what "it" may mean)."""

    rng: random.Random
    mentioned: set[str] = field(default_factory=set)
    prev: str | None = None

    def __call__(self, oid: str, pronoun: bool = True) -> str:
        kind, letter = oid.rsplit("_", 1)
        r = self.rng.random()
        if oid in self.mentioned:
            if pronoun and oid == self.prev and r < 0.5:
                return "it"
            if oid == self.prev and r < 0.75:
                return f"the same {kind}"
            if r < 0.85:
                return self.rng.choice((f"the {kind}", f"that {kind}"))
        self.mentioned.add(oid)
        name = self.rng.choice((oid, f"{kind} {letter}", f"{kind} {letter}", f"{kind.capitalize()} {letter}",
                                f"{kind}-{letter}"))
        return name + (" " + self.rng.choice(_ASIDE) if self.rng.random() < 0.08 else "")


def _fill(s: Step, refs: _Refs, rng: random.Random, form: str, pronoun: bool) -> tuple[str, str | None]:
    """One clause for ``s`` (form: active, passive, gerund, pp, note) and the single object "it" may then mean."""
    op = type(s).__name__
    entries = NOTEBOOK_VERBS[op]
    if isinstance(s, HeatChill):
        entries = _HOLD + (_HOT if s.temp_c > 25 else _COLD if s.temp_c < 18 else ())
    if form in ("gerund", "pp"):
        entries = tuple(e for e in entries if e[1] is not None)
    imp, ger, pp, active, passive = rng.choice(entries)
    slots: dict[str, str] = {}
    focus: str | None = None
    if isinstance(s, Add):
        slots = {"q": volume(s.volume_ml, rng), "r": rng.choice(_REAGENT[s.reagent]), "v": refs(s.vessel, pronoun)}
        focus = s.vessel
        note = rng.choice(("{v}: {q} {r}", "{v}: + {q} {r}", "{v} <- {q} of {r}", "{q} {r} into {v}"))
    elif isinstance(s, Transfer):
        slots = {"q": volume(s.volume_ml, rng), "src": refs(s.from_vessel, pronoun), "dst": refs(s.to_vessel, pronoun)}
        note = rng.choice(("{src} -> {dst}, {q}", "{src} → {dst} ({q})", "{q}: {src} → {dst}"))
    elif isinstance(s, Stir):
        t, v = duration(s.time_s, rng), refs(s.vessel, pronoun)
        has = s.stir_speed_rpm != 250.0 or rng.random() < 0.15
        sp = speed(s.stir_speed_rpm, rng) if has else ""
        frames = (("for {t} at {s}", "at {s} for {t}", "({s}, {t})", "for {t} (at {s})", "for {t} @ {s}")
                  if has else ("for {t}", "for {t}", "for exactly {t}", "({t})"))
        slots = {"v": v, "sp": rng.choice(frames).format(t=t, s=sp)}
        focus = s.vessel
        note = "{v}: stir {t} @ {s}" if has else "{v}: stir {t}"
        note = note.replace("{t}", t).replace("{s}", sp)
    elif isinstance(s, HeatChill):
        t, c, v = duration(s.time_s, rng), temperature(s.temp_c, rng), refs(s.vessel, pronoun)
        prep = "to" if imp in ("heat", "warm", "cool", "chill", "bring") else "at"
        frames = (f"{prep} {{c}} for {{t}}", "for {t} at {c}", f"{prep} {{c}} ({{t}})",
                  f"{prep} {{c}} and leave it there for {{t}}" if prep == "to" else "at {c} for {t}")
        slots = {"v": v, "hc": rng.choice(frames).format(c=c, t=t)}
        focus = s.vessel
        note = rng.choice((f"{v}: {c}, {t}", f"{v} @ {c} for {t}"))
    elif isinstance(s, CleanVessel):
        sv = ""
        if s.solvent is not None:
            solv = rng.choice(_SOLVENT[s.solvent])
            sv = rng.choice((f" with {solv}", f" using {solv}", f" with a little {solv}", f" ({solv})"))
        slots = {"v": refs(s.vessel, pronoun), "sv": sv}
        focus = s.vessel
        note = "{v}: rinse" + (f" ({solv})" if s.solvent is not None else "")
    else:
        assert isinstance(s, Move)
        p = place(s.place, rng)
        station = s.place in ("stirrer", "scale")
        slots = {"o": refs(s.object, pronoun), "p": p,
                 "to": rng.choice(("to", "over to", "onto") if station else ("to", "into")),
                 "on": rng.choice(("on", "onto") if station else ("in", "into"))}
        focus = s.object
        note = rng.choice(("{o} -> {p}", "{o} → {p}", "{o} goes to {p}"))
    if form == "note":
        return note.format(**slots), focus
    pattern = passive if form == "passive" else active
    verb = {"active": imp, "gerund": ger or imp, "pp": pp}.get(form, imp)
    text = pattern.format(verb=verb, pp=pp, be=rng.choice(_BE), **slots)
    text = re.sub(r"\b(\w+) (up|out) it\b", r"\1 it \2", text)  # "top it up", not "top up it"
    if form in ("active", "passive") and rng.random() < 0.12:
        text += " " + rng.choice(_PURPOSE[op])
    return text, focus


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _stop(text: str) -> str:
    return "" if text.endswith(".") else "."


def _prose(steps: list[Step], clause: Callable[[Step, str, bool], str], rng: random.Random) -> str:
    """Chatty prose: connectives, "..., but before that, ..." (last pair only), "after/once ..." clauses."""
    parts: list[str] = []
    i = 0
    while i < len(steps):
        a, b = steps[i], steps[i + 1] if i + 1 < len(steps) else None
        sep = rng.choice((", then ", "; then ", ". Then ", ", and then ", " and ", "; ", ". After that, ",
                          ". Once that's done, ", " - then "))
        if not parts:
            sep = ""
        kind = rng.randrange(4) if b is not None and rng.random() < 0.35 else -1
        if kind in (0, 1) and i + 2 < len(steps):
            kind += 2  # reversed order only for the last pair, so that no later "then" is ambiguous
        if kind >= 0 and b is not None:
            sep = sep and rng.choice((". ", "; "))
            if kind == 0:
                text = f"{clause(b, 'active', True)}, but before that, {clause(a, 'active', True)}"
            elif kind == 1:
                text = f"before {clause(b, 'gerund', False)}, {clause(a, 'active', True)}"
            elif kind == 2:
                text = f"after {clause(a, 'gerund', False)}, {clause(b, 'active', True)}"
            else:
                text = f"once you have {clause(a, 'pp', False)}, {clause(b, 'active', True)}"
            i += 2
        else:
            text = clause(a, rng.choices(("active", "passive"), weights=(75, 25))[0], True)
            i += 1
        parts.append(sep + (_cap(text) if sep.endswith(". ") else text))
    opening = rng.choice(_OPEN)
    body = "".join(parts)
    return opening + (_cap(body) if opening == "" else body) + _stop(body) + rng.choice(_CLOSE)


def notebook_realise(steps: list[Step], rng: random.Random) -> str:
    """One instruction for ``steps`` in this split's styles: chatty prose, lists, or notebook lines."""
    refs = _Refs(rng)
    style = rng.choices(("prose", "lines", "numbered", "sequence"), weights=(50, 15, 20, 15))[0]

    def clause(s: Step, form: str, pronoun: bool) -> str:
        text, focus = _fill(s, refs, rng, form, pronoun)
        refs.prev = focus
        return text

    if style == "prose":
        return _prose(steps, clause, rng)
    forms = ("active", "passive", "note")
    lines = [_cap(clause(s, rng.choices(forms, weights=(70, 20, 10))[0], True)) for s in steps]
    if style == "lines":
        sep = rng.choice(("\n", "\n", ";\n", "; "))
        bullet = "" if sep == "; " else rng.choice(("", "- ", "* ", "• "))
        return sep.join(bullet + x for x in lines)
    if style == "numbered":
        mark = rng.choice(("{n}) ", "{n}. ", "({n}) ", "Step {n}: ", "{a}) "))
        sep = rng.choice(("\n", "; "))
        return sep.join(mark.format(n=k + 1, a="abc"[k]) + x for k, x in enumerate(lines))
    if len(lines) == 1:
        opening = rng.choice(_OPEN)
        return opening + (lines[0] if opening == "" else lines[0][0].lower() + lines[0][1:]) + _stop(lines[0])
    heads = ("First, ", "Then ") if len(lines) == 2 else ("First, ", "Next, ", "Finally, ")
    return " ".join(h + x[0].lower() + x[1:] + _stop(x) for h, x in zip(heads, lines, strict=True))


def _stretch(s: Step, rng: random.Random) -> Step:
    """A third of Stir/HeatChill times become whole or half minutes (t * 30 or t * 60 s, at most 30 min)."""
    if isinstance(s, Stir | HeatChill) and rng.random() < 0.33:
        return msgspec.structs.replace(s, time_s=s.time_s * rng.choice((30.0, 60.0)))
    return s


def notebook_pairs(seed: int, n: int) -> list[XdlPair]:
    """``n`` feasible samples worded in this split's styles, deterministic in ``seed`` (stream ``xdl/dev3/{seed}``)."""
    rng = random.Random(f"xdl/dev3/{seed}")
    out: list[XdlPair] = []
    for p in draw_pairs(rng, n, lambda steps, r: "", "heldout"):
        steps = [_stretch(s, rng) for s in p.steps]
        out.append(XdlPair(notebook_realise(steps, rng), p.inventory, tuple(steps), "heldout"))
    return out
