"""How a Zenoh sample becomes an MCAP channel: topic, message encoding, schema and metadata.

One channel per (key, Zenoh encoding, content, part). Normally that is one channel per key; a key
that carries two encodings (a service's ``application/json;Heartbeat@1`` and a zenoh-cli put's
``zenoh/bytes``) gets one channel per encoding, so that ``play`` can restore each message's
encoding exactly. Channel metadata always holds ``zenoh_key``, ``zenoh_encoding``, ``zenoh_part``,
``content`` and ``route`` (the table key relative to the root, "" when the key is not in the table).

Content:
- ``json``: message encoding ``json``. The schema is the ``jsonschema`` of the msgspec type, named
  ``Name@1``: the type named by the encoding (``application/json;Name@1``) when the table knows
  it (this is what types a ``--prefix``ed replay), else the type of the key's route. A key with no
  known type (an ad-hoc zenoh-cli key) gets a **schemaless** json channel (schema id 0), which the
  MCAP spec allows for json; we do not invent a permissive schema that could be wrong.
- ``raw``: payloads that are not JSON (camera frames, anything with a binary encoding). The bytes
  are written verbatim on a schemaless channel whose message encoding is the Zenoh encoding
  string itself (e.g. ``image/raw;rgb8``), so nothing is re-encoded.

Parts: a sample's payload goes on topic ``<key>``. Its Zenoh attachment, when it has one (the JSON
header of a binary route, the request id of an event), goes on topic ``<key>#attachment`` as a
message with the same ``sequence`` and ``log_time``, written just before the payload. A DELETE
sample goes on ``<key>#delete`` with empty data. ``#`` can never occur in a Zenoh key, so these
topics cannot collide with a real key.

Invalid payloads: a JSON payload that does not decode into its type (the type its encoding names,
which must be the route's type when the key is in the table) is never written under that type's
schema. Its bytes go verbatim on the schemaless topic ``invalid/<key>`` (part ``invalid``, metadata
``expected_schema``), and the decode error, just before it with the same sequence, on
``invalid/<key>#error`` (part ``error``: JSON ``{"error", "expected_schema", "attachment"}``, the
sample's attachment as text). ``play`` never replays them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import msgspec

from recorder.keys import under
from schemas.base import Message
from schemas.jsonschema import schema_bytes
from schemas.keys import Route
from schemas.table import TABLE, message_types

Part = Literal["payload", "attachment", "delete", "invalid", "error"]
Content = Literal["json", "raw"]
PARTS: tuple[Part, ...] = ("payload", "attachment", "delete", "invalid", "error")
TOPIC_SUFFIX: dict[Part, str] = {"payload": "", "attachment": "#attachment", "delete": "#delete", "invalid": "",
                                 "error": "#error"}
INVALID_PREFIX = "invalid/"
COMPANION_PARTS = ("attachment", "error")  # parts written just before their sample, not samples themselves

JSON_ENCODINGS = ("application/json", "text/json")
# Encodings that say "not JSON" outright; anything else (zenoh/bytes from zenoh-cli, text/plain)
# is JSON exactly when it parses as JSON.
BINARY_ENCODINGS = ("image/", "video/", "audio/", "application/octet-stream", "application/cbor",
                    "application/protobuf", "application/cdr", "application/x-")
UNTYPED_ENCODING = "zenoh/bytes"


@dataclass(frozen=True)
class ChannelSpec:
    """Everything needed to register one MCAP channel (and its schema, when it has one)."""

    topic: str
    message_encoding: str
    schema_name: str  # "" for a schemaless channel
    schema_data: bytes
    metadata: dict[str, str]


def topic_of(key: str, part: Part) -> str:
    prefix = INVALID_PREFIX if part in ("invalid", "error") else ""
    return prefix + key + TOPIC_SUFFIX[part]


def is_json(data: bytes) -> bool:
    """True when ``data`` is one complete JSON value (checked without building Python objects)."""
    try:
        msgspec.json.decode(data, type=msgspec.Raw)
    except msgspec.DecodeError:
        return False
    return True


def content_of(encoding: str, data: bytes, part: Part) -> Content:
    """``json`` or ``raw`` for one sample part. Trusts a JSON or binary encoding; checks the rest."""
    if part == "delete":
        return "raw"
    if part == "payload" and encoding.startswith(JSON_ENCODINGS):
        return "json"
    if part == "payload" and encoding.startswith(BINARY_ENCODINGS):
        return "raw"
    return "json" if is_json(data) else "raw"


class _Stamp(msgspec.Struct):
    stamp_ns: int = 0


class _Stamped(msgspec.Struct):
    header: _Stamp | None = None


_stamped = msgspec.json.Decoder(_Stamped)


def header_stamp_ns(data: bytes) -> int:
    """``header.stamp_ns`` of a JSON object (sim time, ns), or 0 when it has none or is not JSON."""
    if data[:1] != b"{":
        return 0
    try:
        h = _stamped.decode(data).header
    except msgspec.DecodeError:
        return 0
    return h.stamp_ns if h is not None and h.stamp_ns > 0 else 0


class Catalog:
    """Maps a sample part to its ChannelSpec, using the key table of ``schemas`` under ``root``."""

    def __init__(self, root: str, table: dict[str, Route] | None = None) -> None:
        self.root = root.strip("/")
        self.table = TABLE if table is None else table
        self.types: dict[str, type[Message]] = {t.schema_name(): t for t in message_types()}
        self._decoders: dict[type[Message], msgspec.json.Decoder[Any]] = {}
        for r in self.table.values():
            for t in (r.type, r.reply):
                if t is not None:
                    self.types.setdefault(t.schema_name(), t)

    def route(self, key: str) -> Route | None:
        """The table route of a full key, or None when the key is not under the root or not in the table."""
        if not under(key, self.root) or key == self.root:
            return None
        return self.table.get(key[len(self.root) + 1:])

    def message_type(self, key: str, encoding: str, part: Part) -> type[Message] | None:
        """The msgspec type whose jsonschema describes this part, or None (schemaless)."""
        route = self.route(key)
        if part == "payload":
            _, _, schema = encoding.partition(";")
            if encoding.startswith(JSON_ENCODINGS) and schema in self.types:
                return self.types[schema]
            return route.type if route is not None and not route.binary else None
        if part == "attachment" and route is not None and route.binary:
            return route.type
        return None

    def check(self, key: str, encoding: str, data: bytes) -> tuple[str, str]:
        """Whether a JSON payload decodes into its type: ("", "") when it does or has no type, else
        (the expected schema name, the decode error)."""
        tp = self.message_type(key, encoding, "payload")
        if tp is None:
            return "", ""
        route = self.route(key)
        if route is not None and not route.binary and tp is not route.type:
            return route.type.schema_name(), f"the encoding names {tp.schema_name()}; {route.rel} carries " \
                f"{route.type.schema_name()}"
        dec = self._decoders.get(tp)
        if dec is None:
            dec = self._decoders[tp] = msgspec.json.Decoder(tp)
        try:
            dec.decode(data)
        except msgspec.DecodeError as exc:  # ValidationError is a DecodeError
            return tp.schema_name(), str(exc)
        return "", ""

    def invalid_spec(self, key: str, encoding: str, part: Part, expected: str) -> ChannelSpec:
        """The flagged channel of a payload that did not decode (``invalid``) or of its error (``error``)."""
        route = self.route(key)
        meta = {"zenoh_key": key, "zenoh_encoding": encoding, "zenoh_part": part,
                "content": "raw" if part == "invalid" else "json", "route": route.rel if route is not None else "",
                "expected_schema": expected}
        enc = (encoding or UNTYPED_ENCODING) if part == "invalid" else "json"
        return ChannelSpec(topic_of(key, part), enc, "", b"", meta)

    def spec(self, key: str, encoding: str, content: Content, part: Part) -> ChannelSpec:
        """The channel for (key, encoding, content, part); see the module docstring for the rules."""
        route = self.route(key)
        meta = {
            "zenoh_key": key,
            "zenoh_encoding": encoding,
            "zenoh_part": part,
            "content": content,
            "route": route.rel if route is not None else "",
        }
        if content == "raw":
            return ChannelSpec(topic_of(key, part), encoding or UNTYPED_ENCODING, "", b"", meta)
        tp = self.message_type(key, encoding, part)
        if tp is None:
            return ChannelSpec(topic_of(key, part), "json", "", b"", meta)
        return ChannelSpec(topic_of(key, part), "json", tp.schema_name(), schema_bytes(tp), meta)
