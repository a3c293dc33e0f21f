"""Spellings of the ``structures`` split (bench/llm_data/structures.py): quantities, places, reagents and object references.

Written without reading the parser. Each function returns an exact rendering of one value: decimal commas
("7,5 mL", "10,0 mL"), trailing zeros ("5.00 mL"), fractions ("7½ mL"), abbreviation dots ("20 sec.",
"5 ml."), stopwatch readings ("1:30 min", "01:30 (mm:ss)", "1′30″"), hyphenated modifiers ("a 20-second stir"),
degrees without a C ("60°", "60 C°"), "1/min" speeds, grid cells by row and column ("row 2, column 3", from the
layout: row 1 nearest the arm, column 1 on its left) and stations named with their cell ("the stirrer (G8)").

    volume(7.5, random.Random(0), euro=True)   # e.g. "7,5 mL"
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from schemas.llm import DEFAULT_STIR_SPEED_RPM, Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number

STIRRER_CELL, SCALE_CELL = "G8", "G5"  # models/lab_layout.json "equipment"
REAGENT = {"water": ("water", "water", "H₂O", "dH2O", "Milli-Q water", "distilled water"),
           "ethanol": ("ethanol", "ethanol", "EtOH", "ethanol (96%)", "abs. ethanol"),
           "methanol": ("methanol", "MeOH", "methanol (HPLC grade)"),
           "acetone": ("acetone", "acetone", "acetone (tech.)"),
           "brine": ("brine", "sat. aq. NaCl", "brine (sat.)"),
           "toluene": ("toluene", "dry toluene", "toluene (anhydrous)"),
           "hexane": ("hexane", "n-hexane", "hexane (95%)"),
           "buffer": ("buffer", "buffer (pH 7)", "phosphate buffer", "buffer (pH 7.4)")}
SOLVENT = {"water": ("water", "distilled water", "H₂O"), "ethanol": ("ethanol", "EtOH"), "acetone": ("acetone",)}
MMOL_PER_ML = {"water": 55.5, "ethanol": 17.1, "methanol": 24.7, "acetone": 13.6, "toluene": 9.41, "hexane": 7.65}
"""Neat liquids only: the "(5.0 mL, 85.5 mmol)" glosses of the paper style (brine and buffer have none)."""


def number(x: float, rng: random.Random, euro: bool = False, paper: bool = False) -> str:
    """``x`` exactly: "7.5", "7,5" (euro), "5.0"/"5.00" (paper), "7½" (halves, sometimes)."""
    if euro:
        return f"{x:.1f}".replace(".", ",") if x != int(x) or rng.random() < 0.5 else format_number(x)
    if paper:
        return rng.choice((f"{x:.1f}", f"{x:.1f}", f"{x:.2f}"))
    if x * 2 == int(x * 2) and x != int(x) and rng.random() < 0.3:
        return f"{int(x)}½"
    return format_number(x)


def volume(v: float, rng: random.Random, euro: bool = False, paper: bool = False) -> str:
    """An exact volume: "5 mL", "5mL", "5 ml.", "7,5 mL", "5.00 mL", "7½ mL"."""
    unit = rng.choice((" mL", " mL", " ml", "mL", " ml.", "ml")) if not paper else " mL"
    return number(v, rng, euro, paper) + unit


def seconds_adj(t: float) -> str:
    """A duration as a hyphenated modifier: 20 -> "20-second", 120 -> "2-minute", 90 -> "90-second"."""
    return f"{int(t // 60)}-minute" if t >= 60 and t % 60 == 0 else f"{format_number(t)}-second"


def duration(t: float, rng: random.Random, euro: bool = False) -> str:
    """An exact duration: "20 s", "20 sec.", "20 secs.", "0:20 min", "00:20 (mm:ss)", "1′30″", "1 min. 30 sec.",
    "1,5 min" (euro)."""
    n = format_number(t)
    m, s = divmod(int(t), 60)
    forms = [f"{n} s", f"{n} s", f"{n} sec.", f"{n} secs.", f"{n} seconds", f"{n}sec", f"{m}:{s:02d} min",
             f"{m:02d}:{s:02d} (mm:ss)"]
    if t >= 60:
        forms += [f"{m}′{s:02d}″", f"{m}'{s:02d}\"", f"{m} min. {s} sec." if s else f"{m} min.",
                  f"{m} min {s} s" if s else f"{m} minutes"]
        if euro and s == 30:
            forms.append(f"{m},5 min")
    return rng.choice(forms)


def temperature(c: float, rng: random.Random) -> str:
    """An exact temperature in °C: "60 °C", "60°", "60° C", "60 C°", "60°c", "60 Celsius"."""
    n = format_number(c)
    return n + rng.choice((" °C", " °C", "°C", "°", "° C", " C°", "°c", " Celsius", " °C"))


def speed(rpm: float, rng: random.Random) -> str:
    """An exact stirring speed: "300 rpm", "300rpm", "300 rotations per minute", "300 rotations/min", "300 1/min"."""
    return format_number(rpm) + rng.choice((" rpm", " rpm", "rpm", " rotations per minute", " rotations/min",
                                            " 1/min", " RPM"))


def place(p: str, rng: random.Random) -> str:
    """A station ("the stirrer (G8)", "the hotplate stirrer", "the lab balance") or a cell ("G-4", "G04",
    "row 1, column 4", "tile G4", "bay G4")."""
    if p == "stirrer":
        return rng.choice(("the stirrer", "the hotplate stirrer", "the stirrer hotplate", "the stirplate",
                           f"the stirrer at {STIRRER_CELL}", f"the stirrer ({STIRRER_CELL})", "the stir plate"))
    if p == "scale":
        return rng.choice(("the scale", "the balance", "the lab balance", f"the balance at {SCALE_CELL}",
                           f"the scale ({SCALE_CELL})", "the weighing scale"))
    n = int(p[1:])
    row, col = (n - 1) // 4 + 1, (n - 1) % 4 + 1
    return rng.choice((p, p, f"G-{n}", f"G{n:02d}", f"tile {p}", f"bay {p}", f"row {row}, column {col}",
                       f"{p} (row {row}, column {col})", f"the cell in row {row}, column {col}"))


def reagent(g: str, rng: random.Random) -> str:
    """A spelling of reagent ``g``, sometimes with a grade or pH that is not a quantity ("buffer (pH 7.4)")."""
    return rng.choice(REAGENT[g])


@dataclass
class Refs:
    """How an object is written. The first mention spells its id ("flask_B", "Flask_B", "flask B"); later ones may
    be "it" or "the mixture" (the single vessel of the clause before), a role from the Transfer just before ("the
    receiving flask", "the source beaker"), or "the <kind>" where that kind is unique in the protocol."""

    rng: random.Random
    shared: set[str]  # kinds with two ids in the protocol
    seen: set[str] = field(default_factory=set)
    prev: str | None = None  # the single object of the clause before
    mix: str | None = None  # the vessel that holds the liquid the clause before worked on
    roles: dict[str, str] = field(default_factory=dict)  # after a Transfer: id -> "receiving"/"source"

    def __call__(self, oid: str, back: bool = True, it: bool = True, mix: bool = True) -> str:
        kind, letter = oid.rsplit("_", 1)
        r = self.rng.random()
        if oid in self.seen:
            if back and it and oid == self.prev and r < 0.3:
                return "it"
            if back and mix and oid == self.mix and r < 0.45:
                return self.rng.choice(("the mixture", "the solution", "the resulting mixture"))
            if back and oid in self.roles and r < 0.7:
                return self.rng.choice((f"the {self.roles[oid]} {kind}",) * 2 + (
                    ("the receiver",) if self.roles[oid] == "receiving" else ("the donor " + kind,)))
            if back and kind not in self.shared and r < 0.85:
                return self.rng.choice((f"the {kind}", f"the same {kind}"))
            return oid
        self.seen.add(oid)
        return self.rng.choice((oid, oid, oid, f"{kind.capitalize()}_{letter}", f"{kind} {letter}"))

    def after(self, prev: str | None, mix: str | None, roles: dict[str, str] | None = None) -> None:
        """Record what the clause just written leaves for the next one to refer back to."""
        self.prev, self.mix, self.roles = prev, mix, roles or {}


_ADV = ("", "", "", " dropwise", " slowly", " carefully")


def stir_tail(s: Stir, rng: random.Random, euro: bool = False) -> str:
    """"for 20 s", "at 300 rpm for 20 s", "for 20 s (300rpm)", "during 20 s at 300 rotations/min"."""
    t = duration(s.time_s, rng, euro)
    if s.stir_speed_rpm == DEFAULT_STIR_SPEED_RPM and rng.random() < 0.85:
        return rng.choice((f"for {t}", f"for {t}", f"during {t}", f"for {t} in total"))
    sp = speed(s.stir_speed_rpm, rng)
    return rng.choice((f"at {sp} for {t}", f"for {t} at {sp}", f"for {t} ({sp})", f"for {t} @{sp}",
                       f"for {t}, speed {sp}"))


def slots(s: Step, refs: Refs, rng: random.Random, back: bool = True, euro: bool = False,
          it: bool = True) -> dict[str, str]:
    """The slot values of ``s``'s patterns; names objects through ``refs`` and records what they leave behind.
    "The mixture" only ever means a vessel that is filled, stirred or held at a temperature."""
    out: dict[str, str] = {"adv": ""}
    match s:
        case Add(vessel=v, reagent=g, volume_ml=x):
            out |= {"q": volume(x, rng, euro), "r": reagent(g, rng), "v": refs(v, back, it), "adv": rng.choice(_ADV)}
            refs.after(v, v)
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
            out |= {"q": volume(x, rng, euro), "src": refs(a, back, it), "dst": refs(b, back, it)}
            refs.after(None, b, {b: "receiving", a: "source"})
        case Stir(vessel=v):
            out |= {"v": refs(v, back, it), "tail": stir_tail(s, rng, euro), "adv": rng.choice(("", "", " magnetically"))}
            refs.after(v, v)
        case HeatChill(vessel=v, temp_c=c, time_s=t):
            out |= {"v": refs(v, back, it), "c": temperature(c, rng), "t": duration(t, rng, euro)}
            refs.after(v, v)
        case CleanVessel(vessel=v, solvent=sol):
            sv = "" if sol is None else rng.choice((" with {x}", " with {x}", " using {x}", " ({x})")).format(
                x=rng.choice(("water", "distilled water", "H₂O") if sol == "water" else (sol,)))
            out |= {"v": refs(v, back, it, False), "sv": sv}
            refs.after(v, None)
        case Move(object=o, place=p):
            station = p in ("stirrer", "scale")
            out |= {"o": refs(o, back, it, False), "p": place(p, rng),
                    "to": "onto" if station else rng.choice(("to", "into")),
                    "at": "on" if station else rng.choice(("at", "in", "on"))}
            refs.after(o, None)
    return out
