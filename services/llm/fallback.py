"""A combined backend: the structured parser first, a language model where the parser does not understand.

The parser refuses in two ways. A refusal about the world (an object not in the inventory, "the bottle"
when there are two, "it" with nothing named before) is a correct answer and stands: a model constrained to
the inventory would only guess. A refusal about the wording (``NotUnderstood``: an operation no verb or
slot decides, a step whose slot the parser could not find) goes to the second backend.

The second backend's answer is kept only when it is grounded in the text (``grounding_issue``): every
number it wrote (volume, time, temperature, speed, grid cell) is a number of the instruction, up to a unit
factor; every object's kind or id is written in the instruction; a station is named by a word for it; a
reagent or solvent appears in it; a CleanVessel, which has no value to check, needs a solvent or a
cleaning verb of the lexicon in the instruction (so "paint beaker_A" stays refused, as the parser refuses
it). So the model can choose the structure but not invent a value or an operation: an instruction that
lacks a stirring time is refused, not completed with a plausible 30 s.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Sequence

from models import CELLS
from schemas.llm import (
    DEFAULT_STIR_SPEED_RPM,
    Add,
    CleanVessel,
    HeatChill,
    InventoryItem,
    Move,
    Step,
    Stir,
    Transfer,
    ValidationIssue,
)
from services.llm.generator import Backend, BackendUnavailable
from services.llm.nlnorm import normalise
from services.llm.parser import GenerationError, NotUnderstood
from services.llm.slots import verbs_in

_NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?")
_FACTORS = (1.0, 60.0, 3600.0, 1000.0, 1e-3, 1 / 60)  # s<-min<-h, mL<-L<-uL, and back
_STATION_WORDS = {"stirrer": ("stir",), "scale": ("scale", "balance", "weigh")}


def _numbers(text: str) -> list[float]:
    return [float(m.group(0)) for m in _NUMBER.finditer(text)]


def _value_in(v: float, nums: Sequence[float], temperature: bool = False) -> bool:
    cands = [n * f for n in nums for f in _FACTORS]
    if temperature:  # kelvin and fahrenheit written in the text
        cands += [n - 273.15 for n in nums] + [(n - 32) * 5 / 9 for n in nums] + [-n for n in nums]
    return any(abs(c - v) <= 1e-3 * max(1.0, abs(v)) for c in cands)


def _objects(s: Step) -> list[str]:
    if isinstance(s, Transfer):
        return [s.from_vessel, s.to_vessel]
    return [s.object if isinstance(s, Move) else s.vessel]


def grounding_issue(steps: Sequence[Step], text: str) -> str | None:
    """Why ``steps`` are not grounded in ``text`` (see the module docstring), or None when they are."""
    t = normalise(text).lower()
    nums = _numbers(t)
    for k, s in enumerate(steps, 1):
        where = f"step {k} ({type(s).__name__})"
        for oid in _objects(s):
            kind = oid.rsplit("_", 1)[0]
            if oid.lower() not in t and not re.search(rf"\b{kind}", t):
                return f"{where}: {oid} is not named in the instruction"
        values: list[tuple[str, float, bool]] = []
        if isinstance(s, (Add, Transfer)):
            values.append(("volume", s.volume_ml, False))
        if isinstance(s, (Stir, HeatChill)):
            values.append(("time", s.time_s, False))
        if isinstance(s, Stir) and (s.stir_speed_rpm != DEFAULT_STIR_SPEED_RPM or "rpm" in t):
            values.append(("stir speed", s.stir_speed_rpm, False))
        if isinstance(s, HeatChill):
            values.append(("temperature", s.temp_c, True))
        for what, v, temp in values:
            if not _value_in(v, nums, temp):
                return f"{where}: the {what} {v:g} is not in the instruction"
        if isinstance(s, Move):
            if s.place in CELLS:
                if not _value_in(float(s.place[1:]), nums):
                    return f"{where}: cell {s.place} is not in the instruction"
            elif not any(w in t for w in _STATION_WORDS.get(s.place, (s.place,))):
                return f"{where}: the {s.place} is not named in the instruction"
        if isinstance(s, CleanVessel) and s.solvent is None and "CleanVessel" not in verbs_in(t):
            return f"{where}: nothing in the instruction says to clean {s.vessel}"
        name = s.reagent if isinstance(s, Add) else s.solvent if isinstance(s, CleanVessel) else None
        if name is not None and name.lower() not in t:
            return f"{where}: {name} is not in the instruction"
    return None


class LazyBackend:
    """A backend built on its first call (a model that takes seconds to load and is rarely needed).
    A factory that raises BackendUnavailable raises it again on every call, naming what is missing."""

    def __init__(self, factory: Callable[[], Backend], name: str) -> None:
        self.name, self._factory = name, factory
        self._backend: Backend | None = None
        self._lock = threading.Lock()

    def generate(self, text: str, inventory: Sequence[InventoryItem],
                 feedback: Sequence[ValidationIssue] = ()) -> list[Step]:
        with self._lock:
            if self._backend is None:
                self._backend = self._factory()
        return self._backend.generate(text, inventory, feedback)


class FallbackBackend:
    """``first`` (the parser); ``second`` (a model) where ``first`` raises NotUnderstood, its answer kept
    only when grounded. ``last_source``: which of the two answered the last call (for the benchmark)."""

    def __init__(self, first: Backend, second: Backend, name: str) -> None:
        self.first, self.second, self.name = first, second, name
        self.last_source = ""

    def generate(self, text: str, inventory: Sequence[InventoryItem],
                 feedback: Sequence[ValidationIssue] = ()) -> list[Step]:
        if feedback and self.last_source == self.second.name:  # the model's answer was refused: its repair round
            reason = "its last answer was refused"
            steps = self.second.generate(text, inventory, feedback)
        else:
            try:
                steps = self.first.generate(text, inventory, feedback)
                self.last_source = self.first.name
                return steps
            except NotUnderstood as e:
                reason = e.message
            self.last_source = self.second.name
            try:
                steps = self.second.generate(text, inventory)
            except BackendUnavailable as exc:
                raise GenerationError("unavailable", f"{reason}; {self.second.name} cannot answer: {exc}") from None
        issue = grounding_issue(steps, text)
        if issue is not None:
            raise GenerationError("invalid_request", f"{reason}; {self.second.name} answered, but {issue}")
        return steps
