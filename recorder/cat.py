"""``cat FILE``: every recorded sample as one NDJSON line, in file (receipt) order.

Line fields: ``key``, ``log_time_ns`` (receipt, Unix ns), ``publish_time_ns`` (header sim stamp,
else receipt), ``sequence``, ``kind`` (put, delete, or invalid with an ``error`` field: a payload
that did not decode into ``schema``), ``encoding`` (Zenoh), ``schema``, ``value`` and
``value_format``: ``json`` (the decoded message), ``text`` (UTF-8 that is not JSON) or ``base64``
(binary payloads such as camera frames). A sample with a Zenoh attachment adds ``attachment`` and
``attachment_format`` with the same rules.
"""

from __future__ import annotations

import base64
from collections.abc import Iterator
from typing import Any, TextIO

import msgspec

from recorder.channels import BINARY_ENCODINGS
from recorder.keys import KeyFilter
from recorder.mcapio import Recorded, Scan

_enc = msgspec.json.Encoder()


def render(data: bytes, content: str, encoding: str) -> tuple[Any, str]:
    """(value, format) of recorded bytes, as described in the module docstring."""
    if content == "json":
        try:
            return msgspec.json.decode(data), "json"
        except msgspec.DecodeError:
            pass
    if not encoding.startswith(BINARY_ENCODINGS):
        try:
            return data.decode("utf-8"), "text"
        except UnicodeDecodeError:
            pass
    return base64.b64encode(data).decode("ascii"), "base64"


def line_of(r: Recorded) -> dict[str, Any]:
    """The NDJSON object of one sample."""
    d: dict[str, Any] = {"key": r.key, "log_time_ns": r.log_time_ns, "publish_time_ns": r.publish_time_ns,
                         "sequence": r.sequence, "kind": r.kind, "encoding": r.encoding, "schema": r.schema}
    d["value"], d["value_format"] = render(r.payload, r.content, r.encoding)
    if r.attachment is not None:
        d["attachment"], d["attachment_format"] = render(r.attachment, "json", "")
    if r.kind == "invalid":
        d["error"] = r.error
    return d


def lines(scan: Scan, keep: KeyFilter, max_messages: int | None = None) -> Iterator[bytes]:
    n = 0
    for r in scan.samples():
        if max_messages is not None and n >= max_messages:
            return
        if keep(r.key):
            n += 1
            yield _enc.encode(line_of(r))


def cat(path: str, keep: KeyFilter, out: TextIO, max_messages: int | None = None) -> Scan:
    """Write NDJSON lines for ``path`` to ``out``; returns the scan (its ``truncated`` says how it ended)."""
    scan = Scan(path)
    for b in lines(scan, keep, max_messages):
        out.write(b.decode("utf-8"))
        out.write("\n")
    return scan
