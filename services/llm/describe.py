"""Protocols in plain words, for the user: what a reading would run, what is about to run.

    describe((Transfer(from_vessel="vial_A", to_vessel="vial_C", volume_ml=4.0),))
    # -> "Transfer 4 mL from vial_A to vial_C"

Every value is the step's own, in the canonical units; a Stir at the default speed does not name it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from schemas.llm import DEFAULT_STIR_SPEED_RPM, Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number


def describe_step(step: Step) -> str:
    """One step in words: "Add 5 mL of water to beaker_A", "Stir flask_B for 20 s at 300 rpm"."""
    match step:
        case Add(vessel=v, reagent=r, volume_ml=ml):
            return f"Add {format_number(ml)} mL of {r} to {v}"
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=ml):
            return f"Transfer {format_number(ml)} mL from {a} to {b}"
        case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
            speed = "" if rpm == DEFAULT_STIR_SPEED_RPM else f" at {format_number(rpm)} rpm"
            return f"Stir {v} for {format_number(t)} s{speed}"
        case HeatChill(vessel=v, temp_c=c, time_s=t):
            return f"Hold {v} at {format_number(c)} °C for {format_number(t)} s"
        case CleanVessel(vessel=v, solvent=sol):
            return f"Clean {v}" + (f" with {sol}" if sol else "")
        case Move(object=o, place=p):
            return f"Move {o} to {p}"
    raise AssertionError(step)


def describe(steps: Sequence[Step]) -> str:
    """A whole protocol in words, its steps joined by ", then "."""
    return ", then ".join(describe_step(s) for s in steps)


_VERB = {"Add": "Add", "Transfer": "Transfer", "Stir": "Stir", "HeatChill": "Hold", "CleanVessel": "Clean",
         "Move": "Move"}


def describe_partial(operator: str, known: Mapping[str, str | float | None]) -> str:
    """An operation that still lacks a value, in words, from the fields it has: "Transfer from vial_A to
    vial_C" (no volume), "Stir beaker_A" (no time)."""
    def num(key: str, unit: str) -> str:
        x = known.get(key)
        return f" {format_number(x)} {unit}" if isinstance(x, float | int) else ""

    def obj(prep: str, key: str) -> str:
        x = known.get(key)
        return f" {prep}{x}" if isinstance(x, str) and x else ""

    verb = _VERB.get(operator, operator)
    if operator == "Add":
        vol, reagent = num("volume_ml", "mL"), known.get("reagent")
        what = f"{vol} of {reagent}" if vol and reagent else vol or (f" {reagent}" if reagent else "")
        return f"{verb}{what}{obj('to ', 'vessel')}"
    if operator == "Transfer":
        return f"{verb}{num('volume_ml', 'mL')}{obj('from ', 'from_vessel')}{obj('to ', 'to_vessel')}"
    if operator == "Move":
        return f"{verb}{obj('', 'object')}"
    if operator == "HeatChill":
        return f"{verb}{obj('', 'vessel')}" + (f" at{num('temp_c', '°C')}" if known.get("temp_c") is not None else "") \
            + (f" for{num('time_s', 's')}" if known.get("time_s") is not None else "")
    return f"{verb}{obj('', 'vessel')}"
