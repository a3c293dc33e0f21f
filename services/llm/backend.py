"""What every XDL backend is and raises: the ``Backend`` protocol and its errors.

``Backend`` turns an instruction into steps; ``GenerationError`` is its refusal of an instruction
(``NotUnderstood`` the refusal about the wording, which a combined backend may pass on to a model); and
``BackendUnavailable`` says that a backend cannot be built here. The generator (``generator.py``) and
every backend (``parser.py``, ``embed.py``, ``openai_backend.py``, ``hf_backend.py``, ``fallback.py``)
import them from here, so that none of them imports another for its interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from schemas.base import ErrorCode
from schemas.llm import InventoryItem, Step, ValidationIssue

__all__ = ["Backend", "BackendUnavailable", "GenerationError", "NotUnderstood"]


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
