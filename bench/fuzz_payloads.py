"""Payloads for the route fuzz (``bench/fuzz.py``): drawn from a route's JSON Schema, valid and malformed.

Valid payloads come from ``hypothesis-jsonschema`` over the schema ``schemas.jsonschema`` exports.
Malformed ones are valid ones with one thing wrong: a field of another JSON type, a required field
missing, a field the type does not have, a string or number as large as the route's size limit
allows, bytes that are not JSON, JSON that is not an object, or an encoding that names another
type. Whether a payload is valid is decided by the JSON Schema itself (``jsonschema``), not by the
mutation that made it: the fuzz then checks that the service's decoder agrees.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, cast

import jsonschema
import msgspec
from hypothesis import strategies as st
from hypothesis.internal.conjecture import utils as cu

from schemas.base import Message
from schemas.jsonschema import root_object_schema
from schemas.keys import Route
from services.runtime.codec import encoding_for
from services.runtime.limits import BusLimits


class _Many:
    """``cu.many`` as hypothesis-jsonschema 0.23 calls it (``more()``, ``reject()``): Hypothesis
    6.177, the only release the mirror has beside it, moved it to ``hypothesis.lowlevel.many``
    with another interface, so the object strategy of hypothesis-jsonschema fails without this."""

    def __init__(self, data: Any, min_size: int, max_size: float, average_size: float) -> None:
        self.data, self.min_size, self.max_size = data, min_size, max_size
        span = max_size - min_size
        self.p = cu._calc_p_continue(average_size - min_size, span) if span > 0 else 0.0
        self.count = self.rejections = 0
        self.stopped = False

    def more(self) -> bool:
        if self.stopped:
            return False
        forced: bool | None = None
        if self.count < self.min_size:
            forced = True
        elif self.count >= self.max_size or self.p <= 0.0:
            forced = False
        elif self.p >= 1.0:
            forced = True
        go = bool(self.data.draw_boolean(self.p if 0.0 < self.p < 1.0 else 0.5, forced=forced))
        self.count += go
        self.stopped = not go
        return go

    def reject(self) -> None:
        self.count -= 1
        self.rejections += 1
        if self.rejections > max(3, 2 * self.count):
            if self.count < self.min_size:
                self.data.mark_invalid()
            self.stopped = True


if not hasattr(cu, "many"):
    cu.many = _Many  # type: ignore[attr-defined]

from hypothesis_jsonschema import from_schema  # noqa: E402  (needs cu.many, above)

HUGE_NUMBERS: tuple[float | int, ...] = (1e308, -1e308, 5e-324, 2**63 - 1, -(2**63), 2**64 - 1, 10**40, -(10**40))
WRONG_TYPES: tuple[Any, ...] = (None, True, 0, -1, 1.5, "", "text", [], [1, "a"], {}, {"k": 1})
BAD_ENCODINGS: tuple[str, ...] = ("image/png", "application/octet-stream", "application/json;NotThisType@1")


def draft7(schema: Any) -> Any:
    """``schema`` with 2020-12's ``prefixItems`` written as draft 7's ``items`` list (msgspec writes
    tuples so; hypothesis-jsonschema knows only the older form and would draw empty arrays)."""
    if isinstance(schema, list):
        return [draft7(s) for s in schema]
    if not isinstance(schema, dict):
        return schema
    out = {k: draft7(v) for k, v in schema.items() if k not in ("prefixItems", "discriminator")}
    if "prefixItems" in schema:
        out["items"] = draft7(schema["prefixItems"])
        out["additionalItems"] = schema.get("items", True)
    return out


@dataclass(frozen=True)
class Payload:
    """One request or command: its bytes, its encoding, how it was made, and whether the route's
    JSON Schema takes it (``valid``: the service must not answer with ``decode``/``validation``;
    not valid: it must)."""

    kind: str
    data: bytes
    encoding: str | None
    valid: bool

    def preview(self, n: int = 160) -> str:
        text = self.data[:n].decode("utf-8", "replace")
        return text + (f"... ({len(self.data)} bytes)" if len(self.data) > n else "")


class RouteSchema:
    """A route's request schema, its validator and its size limit."""

    def __init__(self, route: Route, limits: BusLimits | None = None) -> None:
        self.route = route
        self.type: type[Message] = route.type
        self.schema = root_object_schema(route.type)
        self.validator = jsonschema.Draft202012Validator(self.schema)
        self.encoding = encoding_for(route.type)
        self.limit = (limits or BusLimits()).request_limit(route)

    def takes(self, data: bytes, encoding: str | None) -> bool:
        """Whether the service's decoder should take these bytes: JSON (as msgspec parses it) that
        the schema validates, under this route's encoding or an untyped one."""
        if encoding is not None and encoding != self.encoding and not encoding.startswith("zenoh/"):
            return False
        try:
            doc = msgspec.json.decode(data) if data.strip() else {}
        except msgspec.DecodeError:
            return False
        return bool(self.validator.is_valid(doc))

    def valid_docs(self) -> st.SearchStrategy[dict[str, Any]]:
        return cast(st.SearchStrategy[dict[str, Any]], from_schema(draft7(self.schema)))

    def payloads(self, cap: Any = None) -> st.SearchStrategy[Payload]:
        """Valid payloads (about a third) and malformed ones; ``cap(doc) -> doc`` bounds what a valid
        one asks for (the planner's budget)."""
        docs = self.valid_docs()
        if cap is not None:
            docs = docs.map(cap)
        return st.one_of(
            docs.map(lambda d: ("valid", _dumps(d), self.encoding)),
            docs.map(lambda d: ("valid_untyped", _dumps(d), None)),
            st.tuples(docs, st.data()).map(lambda t: self._mutate(*t)),
            st.tuples(docs, st.data()).map(lambda t: self._mutate(*t)),
            st.tuples(docs, st.data()).map(lambda t: self._mutate(*t)),
            self._not_json(),
        ).map(lambda t: Payload(kind=t[0], data=t[1], encoding=t[2], valid=self.takes(t[1], t[2])))

    def _mutate(self, doc: dict[str, Any], data: st.DataObject) -> tuple[str, bytes, str | None]:
        kind = data.draw(st.sampled_from(("wrong_type", "missing", "extra", "huge", "encoding")), label="mutation")
        paths = list(_paths(doc))
        if kind == "wrong_type" and paths:
            path = data.draw(st.sampled_from(paths), label="field")
            return kind, _dumps(_set(doc, path, data.draw(st.sampled_from(WRONG_TYPES)))), self.encoding
        if kind == "missing":
            required = [(k,) for k in self.schema.get("required", ())]
            if required:
                path = data.draw(st.sampled_from(required), label="field")
                return kind, _dumps({k: v for k, v in doc.items() if k != path[0]}), self.encoding
            return kind, _dumps({}), self.encoding
        if kind == "extra":
            name = data.draw(st.text(min_size=1, max_size=12), label="name")
            value = data.draw(st.sampled_from(WRONG_TYPES), label="value")
            return kind, _dumps({**doc, f"x_{name}": value}), self.encoding
        if kind == "huge":
            return self._huge(doc, paths, data)
        bad = data.draw(st.sampled_from(BAD_ENCODINGS), label="encoding")
        return kind, _dumps(doc), bad

    def _huge(self, doc: dict[str, Any], paths: list[tuple[Any, ...]], data: st.DataObject
              ) -> tuple[str, bytes, str | None]:
        """A field set to a string that fills the route's size limit (less a margin), or a number at
        the edge of what JSON, int64 or float64 hold."""
        strings = [p for p in paths if isinstance(_get(doc, p), str)]
        numbers = [p for p in paths if isinstance(_get(doc, p), int | float) and not isinstance(_get(doc, p), bool)]
        as_string: bool = data.draw(st.booleans(), label="string")
        if strings and as_string:
            path = data.draw(st.sampled_from(strings), label="field")
            room = self.limit - len(_dumps(doc)) - 64
            size = data.draw(st.sampled_from((room, room // 2, 65_537)), label="size")
            return "huge", _dumps(_set(doc, path, "x" * max(size, 1))), self.encoding
        if numbers:
            path = data.draw(st.sampled_from(numbers), label="field")
            return "huge", _dumps(_set(doc, path, data.draw(st.sampled_from(HUGE_NUMBERS)))), self.encoding
        return "huge", _dumps({**doc, "x_huge": "x" * (self.limit // 2)}), self.encoding

    def _not_json(self) -> st.SearchStrategy[tuple[str, bytes, str | None]]:
        enc = self.encoding
        return st.one_of(
            st.binary(max_size=256).map(lambda b: ("bytes", b, enc)),
            st.sampled_from((b"{", b'{"a":', b"[1,2", b"NaN", b"Infinity", b'"\xff\xfe"', b"\x00" * 8,
                             b"{'single': 'quotes'}")).map(lambda b: ("bytes", b, enc)),
            st.sampled_from((b"[]", b"null", b"0", b"true", b'"a string"', b"[{}]")).map(lambda b: ("not_object", b, enc)),
        )


def _dumps(doc: Any) -> bytes:
    return json.dumps(doc, allow_nan=False).encode()


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a value in ``doc`` (keys and list indices), parents before children."""
    out: list[tuple[Any, ...]] = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out += _paths(v, prefix + (k,))
    return out


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    """A copy of ``doc`` with the value at ``path`` replaced."""
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(doc, dict):
        return {**doc, head: _set(doc[head], rest, value)}
    copy = list(doc)
    copy[head] = _set(doc[head], rest, value)
    return copy
