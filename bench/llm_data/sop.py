"""The ``sop`` development split: a chemist's terse SOP phrasing, written without reading the parser.

Ground truth comes from ``templates.draw_pairs`` (the same step mix as every split); a third of the Stir and
HeatChill times are then multiplied by 5, 10 or 30 (at most 15 min), so that "2 min 30 s", "150 sec" and
"00:02:30" occur. The wording is this module's own: numbered SOP steps ("1)", "(i)", "a.", "Step 2 -"),
semicolon bullet lists, nominal steps ("Addition of 5 mL water to beaker_A"), ordinal sequencing without
"then" ("first ..., afterwards ..., finally ..."), polite requests and questions ("could you ...?", "would you
mind stirring ..."), reversed pairs ("...; beforehand, ...", "prior to heating ..., ..."), purpose clauses,
parenthetical notes, role names ("source beaker_A", "receiver flask_B"), and unusual units: "10ml", "10 mls",
"ten millilitres", "0.01 L", "1e1 mL", "00:02:30", "2m30s", "0.25 h", "60 degC", "333.15 K", "+4 oC",
"600 rev min-1", "300 min^-1". Every sentence names every value exactly and every object by its id at least once.

The parser is tuned on its seeds 0-3; seeds 4-5 are not tuned on.

    pairs = sop_pairs(seed=0, n=100)
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec

from bench.llm_data.notebook import spelled_out
from bench.llm_data.templates import XdlPair, draw_pairs
from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number

# (imperative pattern, gerund pattern); slots: {q} volume, {r} reagent, {v} vessel, {src}/{dst} transfer ends,
# {cond} time (and speed), {hc} temperature and time, {sv} solvent phrase, {o} object, {p} place
_Pat = tuple[str, str]
_ADD: tuple[_Pat, ...] = (
    ("add {q} of {r} to {v}", "adding {q} of {r} to {v}"),
    ("add {r} ({q}) to {v}", "adding {r} ({q}) to {v}"),
    ("dispense {q} {r} into {v}", "dispensing {q} {r} into {v}"),
    ("deliver {q} of {r} into {v}", "delivering {q} of {r} into {v}"),
    ("pipette {q} of {r} into {v}", "pipetting {q} of {r} into {v}"),
    ("inject {q} {r} into {v}", "injecting {q} {r} into {v}"),
    ("meter {q} of {r} into {v}", "metering {q} of {r} into {v}"),
    ("charge {v} with {q} {r}", "charging {v} with {q} {r}"),
    ("load {v} with {q} of {r}", "loading {v} with {q} of {r}"),
    ("fill {v} with {q} of {r}", "filling {v} with {q} of {r}"),
    ("supply {v} with {q} of {r}", "supplying {v} with {q} of {r}"),
    ("feed {q} of {r} into {v}", "feeding {q} of {r} into {v}"),
)
_TRANSFER: tuple[_Pat, ...] = (
    ("transfer {q} from {src} to {dst}", "transferring {q} from {src} to {dst}"),
    ("pipette {q} from {src} into {dst}", "pipetting {q} from {src} into {dst}"),
    ("decant {q} of {src} into {dst}", "decanting {q} of {src} into {dst}"),
    ("pour {q} from {src} into {dst}", "pouring {q} from {src} into {dst}"),
    ("move {q} from {src} to {dst}", "moving {q} from {src} to {dst}"),
    ("aspirate {q} from {src} and dispense it into {dst}", "aspirating {q} from {src} and dispensing it into {dst}"),
    ("dispense {q} from {src} into {dst}", "dispensing {q} from {src} into {dst}"),
    ("split off {q} of {src} into {dst}", "splitting off {q} of {src} into {dst}"),
    ("portion {q} out of {src} into {dst}", "portioning {q} out of {src} into {dst}"),
    ("withdraw {q} from {src} and add it to {dst}", "withdrawing {q} from {src} and adding it to {dst}"),
    ("fill {dst} with {q} from {src}", "filling {dst} with {q} from {src}"),
    ("charge {dst} with {q} taken from {src}", "charging {dst} with {q} taken from {src}"),
)
_STIR: tuple[_Pat, ...] = tuple((f"{i} {{v}} {{cond}}", f"{g} {{v}} {{cond}}") for i, g in (
    ("stir", "stirring"), ("agitate", "agitating"), ("mix", "mixing"), ("vortex", "vortexing"),
    ("stir the contents of", "stirring the contents of"), ("blend the contents of", "blending the contents of"))) + (
    ("keep {v} stirring {cond}", "keeping {v} stirring {cond}"),
    ("allow {v} to stir {cond}", "allowing {v} to stir {cond}"),
    ("apply stirring to {v} {cond}", "applying stirring to {v} {cond}"),
)
# HeatChill: (imperative, gerund, preposition before the temperature)
_HOT = (("heat", "heating", "to"), ("warm", "warming", "to"), ("bring", "bringing", "to"))
_COLD = (("cool", "cooling", "to"), ("chill", "chilling", "to"), ("bring", "bringing", "to"))
_HOLD = (("hold", "holding", "at"), ("maintain", "maintaining", "at"), ("incubate", "incubating", "at"),
         ("thermostat", "thermostatting", "at"), ("set", "setting", "to"), ("adjust", "adjusting", "to"),
         ("equilibrate", "equilibrating", "at"), ("keep", "keeping", "at"), ("temper", "tempering", "at"),
         ("leave", "leaving", "at"))
_CLEAN: tuple[_Pat, ...] = tuple((f"{i} {{v}}{{sv}}", f"{g} {{v}}{{sv}}") for i, g in (
    ("clean", "cleaning"), ("rinse", "rinsing"), ("wash", "washing"), ("flush", "flushing"),
    ("decontaminate", "decontaminating"), ("perform a rinse of", "performing a rinse of"))) + (
    ("give {v} a wash{sv}", "giving {v} a wash{sv}"),)
_MOVE: tuple[_Pat, ...] = (
    ("move {o} to {p}", "moving {o} to {p}"),
    ("relocate {o} to {p}", "relocating {o} to {p}"),
    ("reposition {o} at {p}", "repositioning {o} at {p}"),
    ("place {o} {on} {p}", "placing {o} {on} {p}"),
    ("put {o} {on} {p}", "putting {o} {on} {p}"),
    ("send {o} to {p}", "sending {o} to {p}"),
    ("shift {o} over to {p}", "shifting {o} over to {p}"),
    ("bring {o} to {p}", "bringing {o} to {p}"),
    ("transfer {o} to {p}", "transferring {o} to {p}"),
    ("park {o} at {p}", "parking {o} at {p}"),
)
# nominal SOP steps ("Addition of ..."), one per operator family
_NOMINAL = {"Add": ("Addition of {q} of {r} to {v}", "Addition of {r} ({q}) into {v}"),
            "Transfer": ("Transfer of {q} from {src} to {dst}", "Transfer of {q} from {src} into {dst}"),
            "Stir": ("Stirring of {v} {cond}", "Agitation of {v} {cond}"),
            "CleanVessel": ("Cleaning of {v}{sv}", "Rinse of {v}{sv}"),
            "Move": ("Relocation of {o} to {p}", "Transport of {o} to {p}")}
_REAGENT = {"water": ("water", "water", "DI water", "deionised water", "H2O"),
            "ethanol": ("ethanol", "ethanol", "EtOH", "ethyl alcohol", "absolute ethanol"),
            "methanol": ("methanol", "methanol", "MeOH", "methyl alcohol"),
            "acetone": ("acetone", "acetone", "Me2CO"), "brine": ("brine", "brine", "sat. NaCl (brine)"),
            "toluene": ("toluene", "toluene", "PhMe"), "hexane": ("hexane", "hexane", "hexanes", "n-hexane"),
            "buffer": ("buffer", "buffer", "buffer soln.", "assay buffer")}
_SOLVENT = {"water": ("water", "DI water", "H2O"), "ethanol": ("ethanol", "EtOH"), "acetone": ("acetone",)}
_NOTE = ("(in the fume hood)", "(gloves on)", "(gently)", "(see note 1)", "(do not overfill)", "(record the mass)",
         "(cap removed)", "(per SOP)")
_PURPOSE = {"Add": ("to dissolve the residue", "for dilution"), "Transfer": ("for sampling", "to split the sample"),
            "Stir": ("to homogenise", "for thorough mixing"),
            "HeatChill": ("for equilibration", "to dissolve the solid"),
            "CleanVessel": ("to remove residues", "ahead of re-use"), "Move": ("to free up space", "out of the way")}


def volume(v: float, rng: random.Random) -> str:
    """An exact volume: "10ml", "10 mls", "ten millilitres", "0.01 L", "1e1 mL", "10.0 mL", "10 cm³"."""
    n = format_number(v)
    forms = [f"{n}ml", f"{n} mls", f"{n} mL", f"{n} mL", f"{n} ml", f"{format_number(v / 1000)} L", f"{v:.1f} mL",
             f"{n} cm³", f"{n} milliliter"]
    if v.is_integer():
        forms += [f"{spelled_out(int(v))} millilitres", f"{spelled_out(int(v))} mL"]
    if v >= 10:
        forms += [f"{format_number(v / 10)}e1 mL", f"{format_number(v / 10)}E1 ml"]
    return rng.choice(forms)


def clock(t: float) -> str:
    """A duration as a stopwatch reading: 150 -> "00:02:30"."""
    s = int(t)
    return f"{s // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def min_sec(t: float, style: int) -> str:
    """A duration in minutes and seconds: 150 -> "2 min 30 s" (style 0), "2m30s" (1), "2 min 30 sec" (2)."""
    m, s = divmod(int(t), 60)
    if style == 1:
        return f"{m}m{s}s" if s else f"{m}m"
    return f"{m} min" + (f" {s} {'s' if style == 0 else 'sec'}" if s else "")


def duration(t: float, rng: random.Random) -> str:
    """An exact duration in seconds, minutes, min+s, hh:mm:ss, hours or words."""
    n = format_number(t)
    forms = [f"{n} s", f"{n} sec", f"{n} secs", f"{n} seconds", f"{n}s", clock(t)]
    if t.is_integer() and t < 100 and rng.random() < 0.2:
        forms.append(f"{spelled_out(int(t))} seconds")
    if t >= 60:
        forms += [min_sec(t, rng.randrange(3)), clock(t), f"{n} sec"]
        if (t / 6).is_integer():
            forms.append(f"{format_number(t / 60)} min")
        if t == 150:
            forms.append("two and a half minutes")
        if t in (900, 1800):
            forms.append(f"{format_number(t / 3600)} h")
    if t == 30:
        forms.append("half a minute")
    return rng.choice(forms)


def kelvin(c: float) -> str:
    """A Celsius temperature in kelvin, exactly: 60 -> "333.15 K"."""
    return f"{format_number(round(c + 273.15, 2))} K"


def temperature(c: float, rng: random.Random) -> str:
    """An exact temperature: "60 degC", "60°C", "+4 oC", "333.15 K", "sixty degrees Celsius"."""
    n = format_number(c)
    forms = [f"{n} degC", f"{n} °C", f"{n}°C", f"{n} deg. C", f"{n} oC", f"{n} C", f"{n} ℃", kelvin(c),
             f"{n} degrees", f"{n} °C"]
    if 0 < c < 10:
        forms.append(f"+{n} °C")
    if c.is_integer() and rng.random() < 0.15:
        forms.append(f"{spelled_out(int(c))} degrees Celsius")
    return rng.choice(forms)


def speed(rpm: float, rng: random.Random) -> str:
    """An exact stirring speed: "600 rev min-1", "300 min^-1", "300 r/min", "three hundred rpm"."""
    n = format_number(rpm)
    forms = [f"{n} rpm", f"{n} rev min-1", f"{n} rev·min⁻¹", f"{n} min-1", f"{n} min^-1", f"{n} r/min",
             f"{n} revolutions/min", f"{n} RPM"]
    if rpm.is_integer() and rng.random() < 0.15:
        forms.append(f"{spelled_out(int(rpm))} rpm")
    return rng.choice(forms)


def place(p: str, rng: random.Random) -> str:
    """A grid cell ("grid G3", "cell #3", "location G3", "the G3 slot") or a station ("the weighing station")."""
    if p == "stirrer":
        return rng.choice(("the stirrer", "the stir plate", "the stirring station", "the magnetic stirrer"))
    if p == "scale":
        return rng.choice(("the balance", "the scale", "the weighing station", "the balance pan",
                           "the top-pan balance"))
    n = int(p[1:])
    return rng.choice((p, f"grid {p}", f"position {p}", f"cell #{n}", f"grid slot {n}", f"location {p}",
                       f"spot {p}", f"cell no. {n}", f"the {p} slot", f"grid cell number {n}"))


_SRC_ROLE = ("source {x}", "the donor vessel {x}", "{x} (source)")
_DST_ROLE = ("receiver {x}", "the receiving vessel {x}", "target {x}", "{x} (destination)")


@dataclass
class _Refs:
    """Names objects: the id (in several spellings) at first mention, later "it", "the same beaker", "said flask"."""

    rng: random.Random
    mentioned: set[str] = field(default_factory=set)
    prev: str | None = None  # the single object of the previous step, what "it" may mean

    def __call__(self, oid: str, pronoun: bool, role: tuple[str, ...] = ()) -> str:
        kind, letter = oid.rsplit("_", 1)
        r = self.rng.random()
        if oid in self.mentioned and r < 0.8:
            if pronoun and oid == self.prev and r < 0.35:
                return "it"
            return self.rng.choice((f"the same {kind}", f"the {kind}", f"said {kind}", f"this {kind}", oid))
        self.mentioned.add(oid)
        name = self.rng.choice((oid, oid, f"{kind} {letter}", f"{kind.capitalize()} {letter}", f"{kind}-{letter}",
                                f"vessel {oid}" if kind != "box" else oid))
        if role and self.rng.random() < 0.25:
            name = self.rng.choice(role).format(x=name.removeprefix("vessel "))  # not "donor vessel vessel X"
        return name


def _slots(s: Step, refs: _Refs, rng: random.Random, pronoun: bool) -> tuple[dict[str, str], str | None]:
    """The slot values of ``s``'s templates, and the single object "it" may mean afterwards (None after Transfer)."""
    if isinstance(s, Add):
        return {"q": volume(s.volume_ml, rng), "r": rng.choice(_REAGENT[s.reagent]),
                "v": refs(s.vessel, pronoun)}, s.vessel
    if isinstance(s, Transfer):
        return {"q": volume(s.volume_ml, rng), "src": refs(s.from_vessel, pronoun, _SRC_ROLE),
                "dst": refs(s.to_vessel, pronoun, _DST_ROLE)}, None
    if isinstance(s, Stir):
        t = duration(s.time_s, rng)
        if s.stir_speed_rpm == 250.0 and rng.random() < 0.85:
            cond = rng.choice((f"for {t}", f"for {t}", f"({t})", f"- {t}", f"for a period of {t}"))
        else:
            sp = speed(s.stir_speed_rpm, rng)
            cond = rng.choice((f"for {t} at {sp}", f"at {sp} for {t}", f"for {t} ({sp})", f"{t}, {sp}",
                               f"at a rate of {sp} for a period of {t}", f"for {t} with the speed set to {sp}"))
        return {"v": refs(s.vessel, pronoun), "cond": cond}, s.vessel
    if isinstance(s, HeatChill):
        return {"v": refs(s.vessel, pronoun), "c": temperature(s.temp_c, rng), "t": duration(s.time_s, rng)}, s.vessel
    if isinstance(s, CleanVessel):
        sv = ""
        if s.solvent is not None:
            solv = rng.choice(_SOLVENT[s.solvent])
            sv = rng.choice((f" with {solv}", f" using {solv}", f" ({solv})", f" with {solv} as the solvent",
                             f" (solvent: {solv})"))
        return {"v": refs(s.vessel, pronoun), "sv": sv}, s.vessel
    assert isinstance(s, Move)
    station = s.place in ("stirrer", "scale")
    return {"o": refs(s.object, pronoun), "p": place(s.place, rng),
            "on": rng.choice(("on", "onto") if station else ("in", "into", "at"))}, s.object


def _heat(s: HeatChill, slots: dict[str, str], rng: random.Random, gerund: bool, nominal: bool) -> str:
    """A HeatChill clause; the verb agrees with the number (heat above 25 °C, cool below 18 °C)."""
    verbs = _HOLD + (_HOT if s.temp_c > 25 else _COLD if s.temp_c < 18 else ())
    imp, ger, prep = rng.choice(verbs)
    c, t, v = slots["c"], slots["t"], slots["v"]
    if nominal:
        noun = "Heating" if s.temp_c > 25 else "Cooling" if s.temp_c < 18 else "Incubation"
        prep = "to" if noun != "Incubation" else "at"
        return rng.choice((f"{noun} of {v} {prep} {c} for {t}", f"{noun} of {v} {prep} {c} ({t})"))
    frames: tuple[str, ...] = (f"{prep} {c} for {t}", f"for {t} at {c}", f"{prep} {c} ({t})", f"{prep} {c}, duration {t}",
              f"{prep} a temperature of {c} for a period of {t}")
    if imp in ("bring", "set", "adjust"):
        frames = tuple(f for f in frames if f.startswith("to "))  # "bring X to 60 °C ...", never "bring X for ..."
    if imp in ("set", "adjust") and rng.random() < 0.5:
        v = f"the temperature of {v}"
    return f"{ger if gerund else imp} {v} {rng.choice(frames)}"


def clause(s: Step, refs: _Refs, rng: random.Random, form: str, pronoun: bool = True) -> str:
    """One step as an imperative (form "imp"), gerund ("ger") or nominal ("nom") phrase; updates ``refs.prev``."""
    op = type(s).__name__
    slots, focus = _slots(s, refs, rng, pronoun)
    if isinstance(s, HeatChill):
        text = _heat(s, slots, rng, form == "ger", form == "nom")
    elif form == "nom":
        text = rng.choice(_NOMINAL[op]).format(**slots)
    else:
        pats = {"Add": _ADD, "Transfer": _TRANSFER, "Stir": _STIR, "CleanVessel": _CLEAN, "Move": _MOVE}[op]
        text = rng.choice(pats)[form == "ger"].format(**slots)
    refs.prev = focus
    r = rng.random()
    if form != "ger" and r < 0.08:
        text += " " + rng.choice(_PURPOSE[op])
    elif form != "ger" and r < 0.15:
        text += " " + rng.choice(_NOTE)
    return text


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _sop(steps: list[Step], refs: _Refs, rng: random.Random) -> str:
    """Numbered or bulleted SOP steps: "1) ...", "(i) ...", "a. ...", "Step 2 - ...", "- ...;"."""
    roman = ("i", "ii", "iii")
    mark = rng.choice(("{n}) ", "{n}. ", "({n}) ", "({r}) ", "{r}. ", "{a}. ", "{a}) ", "Step {n} - ", "#{n} ",
                       "{n} - ", "- ", "• "))
    sep = rng.choice(("\n", "\n", "; ", " ", ";\n"))
    if mark in ("- ", "• ") and sep in ("; ", " "):
        sep = "\n"
    cap = rng.random() < 0.6
    dot = rng.random() < 0.4 and sep in ("\n", " ")
    lines = []
    for k, s in enumerate(steps):
        text = clause(s, refs, rng, rng.choices(("imp", "nom"), weights=(80, 20))[0])
        text = _cap(text) if cap or text[0].isupper() else text
        lines.append(mark.format(n=k + 1, r=roman[k], a="abc"[k]) + text + ("." if dot else ""))
    head = rng.choice(("", "", "", "Procedure:\n", "Method:\n", "Steps:\n", "Protocol -\n"))
    if head and sep in ("; ", " "):
        head = head.strip() + " "
    return head + sep.join(lines)


_ORDER2 = (("first ", "afterwards "), ("to begin, ", "subsequently, "), ("firstly, ", "secondly, "),
           ("initially ", "after this, "), ("start by {g}", "and finish by {g}"))
_ORDER3 = (("first ", "afterwards ", "finally "), ("to begin, ", "next, ", "to finish, "),
           ("firstly, ", "secondly, ", "lastly, "), ("initially ", "subsequently ", "at the end, "),
           ("start by {g}", "continue by {g}", "and finish by {g}"))


def _ordinal(steps: list[Step], refs: _Refs, rng: random.Random) -> str:
    """Sequenced prose without "then": "First ..., afterwards ..., finally ..."; one step is a bare imperative."""
    if len(steps) == 1:
        return _cap(clause(steps[0], refs, rng, "imp")) + rng.choice((".", "", "."))
    heads = rng.choice(_ORDER2 if len(steps) == 2 else _ORDER3)
    sep = rng.choice((", ", "; ", ". "))
    parts = []
    for k, (h, s) in enumerate(zip(heads, steps, strict=True)):
        text = h.format(g=clause(s, refs, rng, "ger")) if "{g}" in h else h + clause(s, refs, rng, "imp")
        parts.append(_cap(text) if k == 0 or sep == ". " else text)
    return sep.join(parts) + "."


def _request(steps: list[Step], refs: _Refs, rng: random.Random) -> str:
    """A polite request or question: "Could you ..., and afterwards ...?", "Would you mind adding ...?"."""
    gerund = rng.random() < 0.25
    opener = rng.choice(("Would you mind ", "Could you start by ")) if gerund else rng.choice(
        ("Could you ", "Could you please ", "Can you ", "Would you please ", "Kindly ", "Please ", "I'd like you to "))
    form = "ger" if gerund else "imp"
    joins = (" and afterwards ", ", and subsequently ", "; after that, ", ", followed by ", " and, once done, ")
    text = clause(steps[0], refs, rng, form)
    for k, s in enumerate(steps[1:]):
        j = rng.choice(joins)
        last = k == len(steps) - 2
        if len(steps) == 3 and last:
            j = rng.choice((", and finally ", " and lastly ", "; finally, "))
        f = "ger" if gerund or j == ", followed by " else "imp"
        text += j + clause(s, refs, rng, f)
    question = opener.startswith(("Could", "Can", "Would"))
    return opener + text + ("?" if question else ".")


def _reversed(steps: list[Step], refs: _Refs, rng: random.Random) -> str:
    """The last pair in reverse order: "<b>; beforehand, <a>" or "prior to <b-ing>, <a>"; objects named, no "it"."""
    lead = [clause(s, refs, rng, "imp") for s in steps[:-2]]
    a, b = steps[-2], steps[-1]
    kind = rng.randrange(3)
    if kind == 0:
        tb = clause(b, refs, rng, "imp", False)
        text = f"{tb}; beforehand, {clause(a, refs, rng, 'imp', False)}"
    elif kind == 1:
        tb = clause(b, refs, rng, "ger", False)
        text = f"prior to {tb}, {clause(a, refs, rng, 'imp', False)}"
    else:
        ta = clause(a, refs, rng, "imp", False)
        text = f"{ta} prior to {clause(b, refs, rng, 'ger', False)}"
    if lead:
        return _cap(lead[0]) + rng.choice((". Afterwards, ", "; afterwards, ")) + text + "."
    return _cap(text) + "."


def sop_realise(steps: list[Step], rng: random.Random) -> str:
    """One instruction for ``steps``: SOP list, ordinal prose, polite request, or reversed order."""
    refs = _Refs(rng)
    style = rng.choices(("sop", "ordinal", "request", "reversed"), weights=(35, 30, 25, 10))[0]
    if style == "reversed" and len(steps) < 2:
        style = "request"
    realise: dict[str, Callable[[list[Step], _Refs, random.Random], str]] = {
        "sop": _sop, "ordinal": _ordinal, "request": _request, "reversed": _reversed}
    return realise[style](steps, refs, rng)


def _stretch(s: Step, rng: random.Random) -> Step:
    """A third of Stir/HeatChill times are multiplied by 5, 10 or 30 (at most 900 s)."""
    if isinstance(s, Stir | HeatChill) and rng.random() < 0.33:
        f = rng.choice((5.0, 10.0, 30.0))
        return msgspec.structs.replace(s, time_s=min(s.time_s * f, 900.0))
    return s


def sop_pairs(seed: int, n: int) -> list[XdlPair]:
    """``n`` feasible samples in this split's styles, deterministic in ``seed`` (stream ``xdl/dev4/{seed}``)."""
    rng = random.Random(f"xdl/dev4/{seed}")
    out: list[XdlPair] = []
    for p in draw_pairs(rng, n, lambda steps, r: "", "heldout"):
        steps = [_stretch(s, rng) for s in p.steps]
        out.append(XdlPair(sop_realise(steps, rng), p.inventory, tuple(steps), "heldout"))
    return out
