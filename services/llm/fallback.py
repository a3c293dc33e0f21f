"""A combined backend: the structured parser first, a language model where the parser does not understand.

The parser refuses in two ways. A refusal about the world (an object not in the inventory, "the bottle"
when there are two, "it" with nothing named before) is a correct answer and stands: a model constrained to
the inventory would only guess. A refusal about the wording (``NotUnderstood``: an operation no verb or
slot decides, a step whose slot the parser could not find) goes to the second backend.

The second backend's answer is kept only when it is grounded in the text (``grounding_issue``): every
volume, time, temperature and speed it wrote is a quantity of that kind written in the instruction (read
as the parser reads quantities), every grid cell a number in it; every object's kind or id is written in
it; a station is named by a word for it; a reagent or solvent appears in it; a CleanVessel, which has no
value to check, needs a solvent or a cleaning verb of the lexicon (so "paint beaker_A" stays refused, as
the parser refuses it); and where the parser splits the instruction into clauses, one clause holds all of
a step's object and values. So the model can choose the structure but not invent a value or an operation:
an instruction that lacks a stirring time is refused, not completed with a plausible 30 s.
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
from services.llm.backend import Backend, BackendUnavailable, GenerationError, NotUnderstood
from services.llm.chatter import converse
from services.llm.nlnorm import normalise
from services.llm.slots import quantities_in, split_clauses, verbs_in
from services.llm.units import QuantityKind
from services.llm.xdl import object_refs

_NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?")
_STATION_WORDS = {"stirrer": ("stir",), "scale": ("scale", "balance", "weigh")}


def _numbers(text: str) -> list[float]:
    return [float(m.group(0)) for m in _NUMBER.finditer(text)]


def _value_in(v: float, vals: Sequence[float]) -> bool:
    return any(abs(c - v) <= 1e-3 * max(1.0, abs(v)) for c in vals)


def _quantities(t: str) -> dict[QuantityKind, list[float]]:
    """The quantities written in ``t`` with a unit, by kind, read as the parser reads them."""
    out: dict[QuantityKind, list[float]] = {}
    for kind, value in quantities_in(t):
        out.setdefault(kind, []).append(value)
    return out


def _step_issue(s: Step, t: str, quantities: dict[QuantityKind, list[float]], where: str) -> str | None:
    """Why step ``s`` is not grounded in the (normalised, lower-case) text ``t``, whose quantities are
    ``quantities``, or None."""
    for _, oid in object_refs(s):
        kind = oid.rsplit("_", 1)[0]
        if oid.lower() not in t and not re.search(rf"\b{kind}", t):
            return f"{where}: {oid} is not named in the instruction"
    values: list[tuple[str, float, QuantityKind]] = []
    if isinstance(s, (Add, Transfer)):
        values.append(("volume", s.volume_ml, "volume"))
    if isinstance(s, (Stir, HeatChill)):
        values.append(("time", s.time_s, "time"))
    if isinstance(s, Stir) and (s.stir_speed_rpm != DEFAULT_STIR_SPEED_RPM or "speed" in quantities):
        values.append(("stir speed", s.stir_speed_rpm, "speed"))
    if isinstance(s, HeatChill):
        values.append(("temperature", s.temp_c, "temp"))
    for what, v, kind in values:
        if not _value_in(v, quantities.get(kind, [])):
            return f"{where}: the {what} {v:g} is not in the instruction"
    if isinstance(s, Move):
        if s.place in CELLS:
            if not _value_in(float(s.place[1:]), _numbers(t)):
                return f"{where}: cell {s.place} is not in the instruction"
        elif not any(w in t for w in _STATION_WORDS.get(s.place, (s.place,))):
            return f"{where}: the {s.place} is not named in the instruction"
    if isinstance(s, CleanVessel) and s.solvent is None and "CleanVessel" not in verbs_in(t):
        return f"{where}: nothing in the instruction says to clean {s.vessel}"
    name = s.reagent if isinstance(s, Add) else s.solvent if isinstance(s, CleanVessel) else None
    if name is not None and name.lower() not in t:
        return f"{where}: {name} is not in the instruction"
    return None


def grounding_issue(steps: Sequence[Step], text: str) -> str | None:
    """Why ``steps`` are not grounded in ``text`` (see the module docstring), or None when they are.

    Each step must be grounded in the whole instruction and, where the parser splits it into several
    clauses, in one clause that names its object and holds its values: a model that borrows the time of
    "stir flask_B for 30 s" for the clause "sluice beaker_A" is refused."""
    t = normalise(text).lower()
    whole = _quantities(t)
    clauses = [(c, _quantities(c)) for c in (c.text.lower() for c in split_clauses(converse(normalise(text))))]
    for k, s in enumerate(steps, 1):
        where = f"step {k} ({type(s).__name__})"
        issue = _step_issue(s, t, whole, where)
        if issue is not None:
            return issue
        if len(clauses) > 1 and all(_step_issue(s, c, q, where) is not None for c, q in clauses):
            return f"{where}: no one clause of the instruction names its object and holds its values"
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
    only when grounded. ``last_source``: which of the two was asked last (for the benchmark; with
    concurrent calls, of one of them)."""

    def __init__(self, first: Backend, second: Backend, name: str) -> None:
        self.first, self.second, self.name = first, second, name
        self.last_source = ""

    def generate(self, text: str, inventory: Sequence[InventoryItem],
                 feedback: Sequence[ValidationIssue] = ()) -> list[Step]:
        # stateless routing: the parser is deterministic, so on a repair round it refuses the wording again
        # exactly when the refused answer was the model's, and the model then gets the validator's issues
        self.last_source = self.first.name
        try:
            return self.first.generate(text, inventory, feedback)
        except NotUnderstood as e:
            reason = e.message
        self.last_source = self.second.name
        try:
            steps = self.second.generate(text, inventory, feedback)
        except BackendUnavailable as exc:
            raise GenerationError("unavailable", f"{reason}; {self.second.name} cannot answer: {exc}") from None
        issue = grounding_issue(steps, text)
        if issue is not None:
            raise GenerationError("invalid_request", f"{reason}; {self.second.name} answered, but {issue}")
        return steps
