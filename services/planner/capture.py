"""Failed plan requests kept for replay: a corpus of the hard cases a real run met.

With ``AUTOCHEM_PLANNER_CAPTURE=<file>`` set, every request the planner answers with an ``Error``
is appended to that file as one JSON line ``{"request": PlanRequest, "error": Error}`` (the bus
service and the in-process planners alike). ``bench/plan_corpus.py`` replays such a file; this
module is the one place that writes and reads it.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import msgspec

from schemas.base import Error
from schemas.planner import PlanRequest

CAPTURE_ENV = "AUTOCHEM_PLANNER_CAPTURE"
log = logging.getLogger(__name__)


class Captured(msgspec.Struct, frozen=True, kw_only=True):
    """One failed request as it was asked, the error it got, and where it came from (written by
    whoever curates a corpus: the capture leaves it empty)."""

    request: PlanRequest
    error: Error
    source: str = ""


def record_failure(req: PlanRequest, err: Error) -> None:
    """Append ``req`` and ``err`` to the capture file, if one is configured. A file that cannot be
    written is logged, never raised: capture must not change what the planner answers."""
    path = os.environ.get(CAPTURE_ENV, "").strip()
    if not path:
        return
    line = msgspec.json.encode(Captured(request=req, error=err))
    try:
        with open(path, "ab") as f:
            f.write(line + b"\n")
    except OSError as exc:
        log.warning("%s=%s: cannot append the failed request: %s", CAPTURE_ENV, path, exc)


def load_corpus(path: str | Path) -> list[Captured]:
    """Every captured request of ``path``, in order. Raises ValueError naming the file and line of
    one that does not decode."""
    dec = msgspec.json.Decoder(Captured)
    out = []
    for n, line in enumerate(Path(path).read_bytes().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            out.append(dec.decode(line))
        except msgspec.DecodeError as exc:
            raise ValueError(f"{path}:{n}: not a captured plan request: {exc}") from None
    return out
