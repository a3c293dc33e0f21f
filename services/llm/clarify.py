"""A question instead of a bare refusal: from a backend's refusal, what is missing or ambiguous and the
readings most likely meant (``schemas.llm.Clarification``).

- ``AmbiguousObject`` ("the vial" with vial_A and vial_C present): the instruction is read again with
  the words replaced by each matching id in turn; every reading that the backend turns into a protocol
  and the validator accepts is offered ("did you mean: Transfer 4 mL from vial_A to vial_C?").
- ``MissingValue`` (a Transfer or Add with no volume, a Stir with no time), and ``UnknownVerb`` where
  the verb is a known one whose slots are missing ("transfer from vial_A to vial_C"): the question names
  the value; no reading is offered, since any value would be made up.
- ``UnknownVerb`` ("claen beaker_A"): the nearest known verbs by edit similarity (rapidfuzz's
  normalised Damerau-Levenshtein similarity over the lexicon's verbs, so that a swapped pair of letters
  counts as one edit; at least ``MIN_SIMILARITY``) name up to three operators; the instruction is read
  again with each operator's own verb in place of the unknown one.

A reading is always the backend's own answer to an instruction that differs from the user's only in the
words the question is about, so each of its values, objects and places is written in the instruction
(or is a documented default: the Stir speed). Nothing here runs a protocol: the user picks a reading.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from rapidfuzz import process
from rapidfuzz.distance import DamerauLevenshtein

from schemas.llm import OPERATORS, Clarification, InventoryItem, Operator, Reading
from services.llm.backend import AmbiguousObject, Backend, BackendUnavailable, GenerationError, MissingValue, UnknownVerb
from services.llm.describe import describe, describe_partial
from services.llm.lexicon import BASE_VERBS, TRAIN_LEXICON
from services.llm.validator import Validator
from services.llm.xdl import render

MAX_READINGS = 3
MIN_SIMILARITY = 0.7
"""Normalised Damerau-Levenshtein similarity (0..1) below which a known verb is not offered for an unknown
one: "claen" -> "clean" and "mvoe" -> "move" are 0.8 and 0.75, "paint" -> "pour" 0.2."""

CANONICAL_VERB: dict[Operator, str] = {op: TRAIN_LEXICON[op][0][0] for op in OPERATORS}
"""The verb a reading writes for an operator: add, transfer, stir, heat, clean, move."""
_VERBS: list[tuple[str, Operator]] = sorted({(v, op) for op in OPERATORS
                                             for v in (*BASE_VERBS.get(op, ()), CANONICAL_VERB[op])})
_ASK = {"volume_ml": "how many mL?", "time_s": "for how long?", "temp_c": "at what temperature?",
        "reagent": "which reagent?", "place": "to which place (G1..G12, stirrer or scale)?",
        "from_vessel": "from which vessel?", "to_vessel": "into which vessel?"}
_NAME = {"volume_ml": "volume", "time_s": "time", "temp_c": "temperature", "reagent": "reagent", "place": "place",
         "from_vessel": "source", "to_vessel": "destination"}


def clarify(error: GenerationError, text: str, inventory: Sequence[InventoryItem], backend: Backend,
            validator: Validator) -> Clarification | None:
    """The question for ``error`` (a refusal of ``text`` by ``backend``), or None when the refusal is not
    one of the three kinds above. Never raises for a backend's refusal of a re-reading."""
    if isinstance(error, AmbiguousObject):
        return _ambiguous(error, text, inventory, backend, validator)
    if isinstance(error, MissingValue):
        field = error.field
        if field == "reagent" and error.known.get("volume_ml") is None:
            field = "volume_ml"  # "add water to flask_B": a reagent is read only with its amount
        return _missing(error.operator, field, error.known, error.words)
    if isinstance(error, UnknownVerb):
        if (op := _known_verb(error.verb)) is not None and (needed := _first_missing(op)) is not None:
            return _missing(op, needed, _known_objects(op, error.objects), error.words)
        return _unknown_verb(error, text, inventory, backend, validator)
    return None


def _missing(operator: str, field: str, known: dict[str, str | float | None], words: str) -> Clarification:
    what = describe_partial(operator, known)
    return Clarification(kind="missing_value", words=words, operator=_op(operator), field=field,
                         question=f"{what}: {_ASK.get(field, field + '?')} The instruction gives no "
                                  f"{_NAME.get(field, field)}.")


_REQUIRED: dict[Operator, tuple[str, ...]] = {"Add": ("volume_ml",), "Transfer": ("volume_ml",), "Stir": ("time_s",),
                                              "HeatChill": ("temp_c", "time_s"), "CleanVessel": (), "Move": ("place",)}


def _first_missing(op: Operator) -> str | None:
    """The first value ``op`` needs; an UnknownVerb clause has none of them (its slots allow only a cleaning)."""
    return next(iter(_REQUIRED[op]), None)


def _known_verb(verb: str) -> Operator | None:
    """The operator of a word of ``verb`` that is itself a known verb of exactly one operator's reading here
    (the canonical verbs first: "transfer" is Transfer), else None."""
    words = verb.split()
    for op, v in CANONICAL_VERB.items():
        if v in words:
            return op
    ops = {op for v, op in _VERBS if v in words}
    return ops.pop() if len(ops) == 1 else None


def _known_objects(op: Operator, objects: Sequence[tuple[str, str]]) -> dict[str, str | float | None]:
    ids = [o for o, _ in objects]
    if op == "Transfer":
        src = next((o for o, r in objects if r == "src"), next(iter(ids), None))
        dst = next((o for o, r in objects if r == "dst" and o != src), next((o for o in ids if o != src), None))
        return {"from_vessel": src, "to_vessel": dst}
    if op == "Add":
        return {"vessel": next((o for o, r in objects if r == "dst"), next(iter(ids), None))}
    return {"object" if op == "Move" else "vessel": next(iter(ids), None)}


def _op(name: str) -> Operator | None:
    return next((o for o in OPERATORS if o == name), None)


def _reading(text: str, inventory: Sequence[InventoryItem], backend: Backend, validator: Validator) -> Reading | None:
    """The backend's protocol for ``text`` if the validator accepts it; a reading that still lacks a value
    where the backend says so; else None."""
    try:
        steps = backend.generate(text, inventory)
    except MissingValue as e:
        return Reading(text=describe_partial(e.operator, e.known), missing=(e.field,))
    except UnknownVerb as e:  # "move beaker_A": a verb of several operations, and no slot to tell which
        op = _known_verb(e.verb)
        needed = _first_missing(op) if op is not None else None
        if op is None or needed is None:
            return None
        return Reading(text=describe_partial(op, _known_objects(op, e.objects)), missing=(needed,))
    except (GenerationError, BackendUnavailable):
        return None
    if not steps or not validator.validate_steps(steps, inventory).ok:
        return None
    return Reading(text=describe(steps), xdl=render(steps, inventory), steps=tuple(steps))


def _ambiguous(error: AmbiguousObject, text: str, inventory: Sequence[InventoryItem], backend: Backend,
               validator: Validator) -> Clarification:
    # the kind noun with the determiners before it, not a written id ("vial_A", "vial A")
    words = re.compile(rf"\b(?:(?:the|that|this|said|same)\s+)*{re.escape(error.kind_word)}s?\b(?!(?-i:\s+[A-D]\b))",
                       re.IGNORECASE)
    readings: list[Reading] = []
    if words.search(text):
        for oid in error.candidates:
            r = _reading(words.sub(oid, text, count=1), inventory, backend, validator)
            if r is not None and r not in readings:
                readings.append(r)
    readings = readings[:MAX_READINGS]
    ask = f"{error.words!r} could be {_or(error.candidates)}"
    ask += f"; did you mean: {_or([_shown(r) for r in readings])}?" if readings else ": which one?"
    return Clarification(kind="ambiguous_object", words=error.words, question=ask, candidates=tuple(readings))


def nearest_operators(verb: str, limit: int = MAX_READINGS) -> list[Operator]:
    """The operators whose known verbs are nearest ``verb`` (each word of it tried), best first."""
    best: dict[Operator, float] = {}
    for word in verb.split():
        for _, score, k in process.extract(word, [v for v, _ in _VERBS], scorer=DamerauLevenshtein.normalized_similarity,
                                           limit=None, score_cutoff=MIN_SIMILARITY):
            op = _VERBS[k][1]
            best[op] = max(best.get(op, 0.0), score)
    return sorted(best, key=lambda o: (-best[o], OPERATORS.index(o)))[:limit]


def _unknown_verb(error: UnknownVerb, text: str, inventory: Sequence[InventoryItem], backend: Backend,
                  validator: Validator) -> Clarification:
    ops = nearest_operators(error.verb)
    words = [w for w in error.verb.split() if re.search(rf"\b{re.escape(w)}\b", text, re.IGNORECASE)]
    readings: list[Reading] = []
    if words:
        where = re.compile(rf"\b{re.escape(words[0])}\b", re.IGNORECASE)
        for op in ops:
            r = _reading(where.sub(CANONICAL_VERB[op], text, count=1), inventory, backend, validator)
            if r is not None and r not in readings:
                readings.append(r)
    shown = error.verb or error.words
    if readings:
        ask = f"{shown!r} is not a known operation; did you mean: {_or([_shown(r) for r in readings])}?"
    else:
        ask = f"{shown!r} is not a known operation: say which of {', '.join(OPERATORS)} to do."
    return Clarification(kind="unknown_verb", words=error.words, question=ask, candidates=tuple(readings))


def _shown(r: Reading) -> str:
    """A reading as the question offers it: "Stir beaker_A (for how long?)" where it still lacks a value."""
    return r.text + "".join(f" ({_ASK.get(m, m + '?')})" for m in r.missing)


def _or(items: Sequence[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]
