"""What every XDL backend is and raises: the ``Backend`` protocol and its errors.

``Backend`` turns an instruction into steps; ``GenerationError`` is its refusal of an instruction
(``NotUnderstood`` the refusal about the wording, which a combined backend may pass on to a model); and
``BackendUnavailable`` says that a backend cannot be built here. Three refusals say what a question to
the user needs (services/llm/clarify.py): ``AmbiguousObject``, ``MissingValue`` and ``UnknownVerb``. The
generator (``generator.py``) and every backend (``parser.py``, ``embed.py``, ``openai_backend.py``,
``hf_backend.py``, ``fallback.py``) import them from here, so that none of them imports another for its interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from schemas.base import ErrorCode
from schemas.llm import InventoryItem, Step, ValidationIssue

__all__ = ["AmbiguousObject", "Backend", "BackendUnavailable", "GenerationError", "MissingValue", "NotUnderstood",
           "UnknownVerb"]


class Backend(Protocol):
    """Text -> steps, constrained to the inventory's ids. ``feedback``: the validator's issues on the
    previous round's output ([] on the first round). Raises GenerationError when the text cannot be
    turned into steps; never returns coordinates."""

    name: str

    def generate(self, text: str, inventory: Sequence[InventoryItem],
                 feedback: Sequence[ValidationIssue] = ()) -> list[Step]: ...


class BackendUnavailable(RuntimeError):
    """A backend cannot be built here: an optional package, a model file or an endpoint setting is
    missing. The message names what to install or set."""


class GenerationError(Exception):
    """The instruction cannot be turned into a protocol as written. ``message`` says why, in words."""

    def __init__(self, code: ErrorCode, message: str, object_id: str | None = None, step: int | None = None):
        super().__init__(message)
        self.code: ErrorCode = code
        self.message = message
        self.object_id = object_id
        self.step = step


class NotUnderstood(GenerationError):
    """A refusal about the wording, not the world: no verb or slot decides the operation, or a step's slot
    was not found. (An unknown or ambiguous object is a plain GenerationError.) A combined backend may ask
    a model instead (services/llm/fallback.py)."""

    def __init__(self, message: str) -> None:
        super().__init__("invalid_request", message)


class AmbiguousObject(GenerationError):
    """Words that match several objects ("the vial" with vial_A and vial_C present). ``words``: as written
    (normalised); ``kind_word``: the kind noun in them ("vial"); ``candidates``: the matching ids."""

    def __init__(self, message: str, words: str, kind_word: str, candidates: Sequence[str]) -> None:
        super().__init__("invalid_request", message)
        self.words = words
        self.kind_word = kind_word
        self.candidates = tuple(candidates)


class MissingValue(NotUnderstood):
    """An operation lacks a value it needs ("transfer from vial_A to vial_C": no volume). ``operator``;
    ``field``: the Step field missing (``volume_ml``, ``time_s``, ``temp_c``, ``reagent``, ``place``,
    ``to_vessel``); ``known``: the fields the clause did give; ``words``: the clause."""

    def __init__(self, message: str, operator: str, field: str, known: dict[str, str | float | None],
                 words: str) -> None:
        super().__init__(message)
        self.operator = operator
        self.field = field
        self.known = dict(known)
        self.words = words


class UnknownVerb(NotUnderstood):
    """A clause whose verb decides the operation and is not known ("claen beaker_A"), or is a verb of several
    operations that the clause's slots do not decide ("transfer from vial_A to vial_C": no volume). ``verb``:
    the words left once objects and function words are removed; ``words``: the clause; ``objects``: the
    objects it names, each with its role (``src``, ``dst`` or ``""``)."""

    def __init__(self, message: str, verb: str, words: str, objects: Sequence[tuple[str, str]] = ()) -> None:
        super().__init__(message)
        self.verb = verb
        self.words = words
        self.objects = tuple(objects)
