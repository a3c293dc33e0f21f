"""Validate messages against Foxglove's published JSON Schemas, as vendored in ``schemas/foxglove_jsonschema``."""

from __future__ import annotations

import json
from typing import Any

import jsonschema

from schemas.viz import SCHEMA_DIR


def published_schema(schema_name: str) -> dict[str, Any]:
    """The vendored schema file of ``foxglove.X``, read from disk (not through the code under test)."""
    prefix = "foxglove."
    assert schema_name.startswith(prefix), schema_name
    schema: dict[str, Any] = json.loads((SCHEMA_DIR / f"{schema_name[len(prefix):]}.json").read_text())
    assert schema["title"] == schema_name
    return schema


def validate(schema_name: str, message: Any) -> None:
    """Raise jsonschema.ValidationError when ``message`` (decoded JSON) breaks the published schema."""
    schema = published_schema(schema_name)
    jsonschema.validators.validator_for(schema)(schema, format_checker=jsonschema.FormatChecker()).validate(message)
