"""Encode and decode bus payloads: JSON via msgspec, decoded once, at the edge, into typed messages.

A failure becomes an ``Error`` that names the offending field, never an exception that escapes
into a Zenoh callback and never a silent drop.
"""

from __future__ import annotations

import re
from typing import Generic, TypeVar

import msgspec

from schemas.base import Error, Message

M = TypeVar("M", bound=Message)

JSON = "application/json"
_FIELD_PATTERNS = (
    re.compile(r"at `\$\.([^`]+)`"),
    re.compile(r"missing required field `([^`]+)`"),
    re.compile(r"unknown field `([^`]+)`"),
)
# Encodings that mean "this is not JSON": camera frames and other bulk data.
_BINARY_PREFIXES = ("image/", "video/", "audio/", "application/octet-stream", "application/cbor")

_encoder = msgspec.json.Encoder()


def encoding_for(tp: type[Message]) -> str:
    """Zenoh encoding string of a message type: ``application/json;Name@1``."""
    return f"{JSON};{tp.schema_name()}"


def encode(msg: Message) -> bytes:
    return _encoder.encode(msg)


def field_of(exc: msgspec.DecodeError) -> str | None:
    """The field a msgspec error points at (``q[2]``, ``text``), or None for malformed JSON."""
    text = str(exc)
    for pat in _FIELD_PATTERNS:
        m = pat.search(text)
        if m:
            return m.group(1)
    return None


class DecodeFailure(Exception):
    """Raised by ``Codec.decode``; carries the typed ``Error`` to send back."""

    def __init__(self, error: Error) -> None:
        super().__init__(error.message)
        self.error = error


class Codec(Generic[M]):
    """One typed decoder per route, built once at start-up."""

    def __init__(self, tp: type[M], key: str) -> None:
        self.type = tp
        self.key = key
        self._decoder = msgspec.json.Decoder(tp)

    def decode(self, payload: bytes, encoding: str | None) -> M:
        """Decode ``payload``. Accepts untyped bytes (zenoh-cli sends ``zenoh/bytes``) that are JSON.

        Raises DecodeFailure with an Error of code ``decode`` (not JSON, or a binary encoding) or
        ``validation`` (JSON, but not this type; the field is named), or when the sender's encoding
        names another schema.
        """
        if encoding and encoding.startswith(_BINARY_PREFIXES):
            raise DecodeFailure(
                Error(code="decode", message=f"{self.key}: expected JSON for {self.type.schema_name()}, "
                      f"got encoding {encoding}")
            )
        if encoding and encoding.startswith(JSON + ";"):
            schema = encoding.split(";", 1)[1]
            if schema and schema != self.type.schema_name():
                raise DecodeFailure(
                    Error(code="validation", message=f"{self.key}: expected {self.type.schema_name()}, "
                          f"got {schema}")
                )
        if not payload.strip():
            payload = b"{}"  # an empty request means "all defaults"; required fields still fail below
        try:
            return self._decoder.decode(payload)
        except msgspec.ValidationError as exc:
            field = field_of(exc)
            raise DecodeFailure(
                Error(code="validation", field=field,
                      message=f"{self.key}: invalid {self.type.schema_name()}: {exc}")
            ) from None
        except msgspec.DecodeError as exc:
            raise DecodeFailure(Error(code="decode", message=f"{self.key}: payload is not valid JSON: {exc}")) from None


_error_decoder = msgspec.json.Decoder(Error)


def decode_error(payload: bytes, key: str) -> Error:
    """Decode an error reply. A reply that is not an Error (a Zenoh timeout says "Timeout") is wrapped."""
    try:
        return _error_decoder.decode(payload)
    except msgspec.DecodeError:
        text = payload.decode("utf-8", "replace").strip()
        message = f"{key}: {text or 'error reply without a payload'}"
        if text.lower() == "timeout":
            return Error(code="timeout", message=message)
        return Error(code="internal", message=message)
