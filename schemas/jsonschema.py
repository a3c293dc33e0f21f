"""JSON Schema export: one dereferenced schema per message type, with an object at the root.

msgspec puts a ``$ref`` at the root; MCAP viewers expect ``"type": "object"`` there, so the root
definition is inlined and the remaining definitions stay under ``$defs``. Foxglove's own types
(``schemas.viz``) export Foxglove's published schemas instead, which viewers know by name.
"""

from __future__ import annotations

import json
from typing import Any

import msgspec

from schemas.base import Message
from schemas.viz import FoxgloveMessage, foxglove_schema


def root_object_schema(tp: type[Message]) -> dict[str, Any]:
    """The JSON Schema of ``tp`` with its own definition inlined at the root; for a Foxglove type,
    Foxglove's published schema (``schemas.viz.foxglove_schema``), as it is."""
    if issubclass(tp, FoxgloveMessage):
        return foxglove_schema(tp)
    s = msgspec.json.schema(tp)
    defs: dict[str, Any] = dict(s.get("$defs", {}))
    ref = s.get("$ref")
    if ref is None:
        return s
    root = dict(defs.pop(ref.split("/")[-1]))
    root["$id"] = tp.schema_name()
    root.setdefault("title", tp.__name__)
    if defs:
        root["$defs"] = defs
    return root


def schema_bytes(tp: type[Message]) -> bytes:
    """``root_object_schema`` as compact JSON bytes, as written into MCAP schema records."""
    return json.dumps(root_object_schema(tp), separators=(",", ":"), sort_keys=True).encode()
