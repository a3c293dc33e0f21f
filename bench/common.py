"""Conventions every benchmark follows: ``--seeds A-B`` (inclusive), JSON with a top-level
``summary``, and a Markdown table on stdout."""

from __future__ import annotations

import json
import math
import os
import pathlib
import time
from collections.abc import Sequence
from typing import Any, TypeVar

T = TypeVar("T")


def parse_seeds(spec: str) -> list[int]:
    """``"3-7"`` -> [3, 4, 5, 6, 7]; ``"5"`` -> [5]. Raises ValueError naming the bad spec."""
    a, sep, b = spec.partition("-")
    try:
        lo, hi = int(a), int(b) if sep else int(a)
    except ValueError:
        raise ValueError(f"--seeds {spec!r} is not a range like 1-30") from None
    if hi < lo:
        raise ValueError(f"--seeds {spec!r}: the end is before the start")
    return list(range(lo, hi + 1))


def percentile(xs: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) by linear interpolation; NaN for an empty sequence."""
    if not xs:
        return math.nan
    s = sorted(xs)
    k = (len(s) - 1) * q / 100
    f = math.floor(k)
    c = min(f + 1, len(s) - 1)
    return s[f] + (s[c] - s[f]) * (k - f)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def write_report(out: pathlib.Path, *, summary: dict[str, Any], header: Sequence[str], rows: Sequence[Sequence[Any]],
                 title: str, **extra: Any) -> str:
    """Write ``{"summary": ..., **extra}`` to ``out`` and print (and return) the Markdown table."""
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"summary": summary, "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **extra}
    out.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    table = f"### {title}\n\n" + markdown_table(header, rows)
    print(table)
    print(f"\n(wrote {out})")
    return table


def write_partial(out: pathlib.Path, summary: dict[str, Any], config: dict[str, object], trials: Sequence[Any]) -> None:
    """The JSON of a long benchmark so far (``summary``, ``config``, ``trials`` as dataclasses),
    replaced atomically after every trial: a run that is killed keeps its last complete file."""
    from dataclasses import asdict

    doc = {"summary": summary, "config": config, "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
           "trials": [asdict(t) for t in trials]}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, default=lambda x: None) + "\n")
    os.replace(tmp, out)


def read_trials(paths: Sequence[str], cls: type[T]) -> tuple[list[T], dict[str, object]]:
    """The trials of earlier runs' JSONs (as ``write_partial`` wrote them) as ``cls`` dataclasses, in
    file order, and a config naming the files and each one's own config: a run split over processes
    (one per core, disjoint seed ranges) is summarised as one. Raises ValueError naming a file that
    holds no trials or a trial ``cls`` cannot take."""
    trials: list[T] = []
    configs = []
    for path in paths:
        doc = json.loads(pathlib.Path(path).read_text())
        if not doc.get("trials"):
            raise ValueError(f"{path}: no trials")
        try:
            trials += [cls(**t) for t in doc["trials"]]
        except TypeError as exc:
            raise ValueError(f"{path}: {exc}") from None
        configs.append({"file": str(path), **doc.get("config", {})})
    return trials, {"merged_from": configs}
