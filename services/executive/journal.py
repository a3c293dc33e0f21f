"""What the executive has committed, kept on disk so that a killed executive loses none of it.

An append-only JSON-lines file (``AUTOCHEM_EXECUTIVE_JOURNAL``), one entry per commitment, each
written and fsync'd before the executive goes on:

- ``started``: a run was accepted (its id and text);
- ``step``: a procedure finished, with what the notebook learned from it (the step and its measured
  pour), under the manifest of the lab reset it happened after;
- ``report``: a run ended, with its final report.

On start the executive reads it back: the last ``MAX_REPORTS`` reports answer ``report`` again, a run
that was started and never reported is reported as failed (the executive stopped during it), and the
notebook re-applies the steps done since the lab's current reset. The file is then rewritten with
only what is still needed, so it stays small. A line that does not decode (a write the kill cut
short) is skipped with a warning naming its line number; every whole line before and after counts.
"""

from __future__ import annotations

import logging
import os
import pathlib
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field

import msgspec

from schemas.base import Error
from schemas.executive import PourOutcome, RunReport
from schemas.llm import Step

log = logging.getLogger("autochem.executive.journal")

MAX_REPORTS = 100
"""How many reports the executive keeps, in memory and in the journal."""
ManifestStamp = tuple[int | None, int]
"""(reset seed, manifest stamp ns): which lab reset a notebook entry builds on."""


class Started(msgspec.Struct, frozen=True, tag="started"):
    run_id: str
    text: str


class StepDone(msgspec.Struct, frozen=True, tag="step"):
    manifest: ManifestStamp
    step: Step
    pour: PourOutcome | None = None


class Reported(msgspec.Struct, frozen=True, tag="report"):
    report: RunReport


Entry = Started | StepDone | Reported


@dataclass
class Recovered:
    """What a journal held: reports by run id (oldest first), and the notebook steps per reset."""

    reports: dict[str, RunReport] = field(default_factory=dict)
    steps: list[StepDone] = field(default_factory=list)

    def steps_since(self, manifest: ManifestStamp) -> list[StepDone]:
        return [s for s in self.steps if tuple(s.manifest) == tuple(manifest)]


def interrupted(started: Started) -> RunReport:
    return RunReport(run_id=started.run_id, text=started.text, status="failed", error=Error(
        code="unavailable", service="executive",
        message="the executive stopped during this run and was restarted; what the run did before is in the "
                "recording, and the lab notebook keeps every procedure it finished"))


class Journal:
    """The file, or nothing (``path`` None: an executive that keeps its state in memory only)."""

    def __init__(self, path: pathlib.Path | None, keep_reports: int = MAX_REPORTS) -> None:
        self.path = path
        self.keep_reports = keep_reports
        self._lock = threading.Lock()
        self._enc = msgspec.json.Encoder()

    def append(self, entry: Entry) -> None:
        """Write ``entry`` and fsync it. An OSError is logged, not raised: a full disk must not stop a
        run halfway (the log says what was not kept)."""
        if self.path is None:
            return
        line = self._enc.encode(entry) + b"\n"
        with self._lock:
            try:
                with open(self.path, "ab") as f:
                    f.write(line)
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as exc:
                log.error("journal %s: could not write a %s entry: %s", self.path, type(entry).__name__, exc)

    def recover(self) -> Recovered:
        """Read the file back (see the module docstring) and rewrite it with what is still needed."""
        out = Recovered()
        if self.path is None or not self.path.exists():
            return out
        dec = msgspec.json.Decoder(Entry)
        open_runs: dict[str, Started] = {}
        with open(self.path, "rb") as f:
            for n, raw in enumerate(f, start=1):
                if not raw.strip():
                    continue
                try:
                    e = dec.decode(raw)
                except msgspec.DecodeError as exc:
                    log.warning("journal %s line %d skipped: %s", self.path, n, exc)
                    continue
                if isinstance(e, Started):
                    open_runs[e.run_id] = e
                elif isinstance(e, Reported):
                    open_runs.pop(e.report.run_id, None)
                    out.reports.pop(e.report.run_id, None)
                    out.reports[e.report.run_id] = e.report
                else:
                    out.steps.append(e)
        for started in open_runs.values():
            out.reports[started.run_id] = interrupted(started)
        while len(out.reports) > self.keep_reports:
            out.reports.pop(next(iter(out.reports)))
        if out.steps:  # only the latest reset's steps can still apply
            last = tuple(out.steps[-1].manifest)
            out.steps = [s for s in out.steps if tuple(s.manifest) == last]
        self._rewrite(out)
        return out

    def _rewrite(self, rec: Recovered) -> None:
        assert self.path is not None
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with open(tmp, "wb") as f:
            for s in rec.steps:
                f.write(self._enc.encode(s) + b"\n")
            for r in rec.reports.values():
                f.write(self._enc.encode(Reported(report=r)) + b"\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)


def journal_from_env(env: Mapping[str, str]) -> Journal:
    """``AUTOCHEM_EXECUTIVE_JOURNAL``: the file (its folder is created); unset or empty: none."""
    raw = env.get("AUTOCHEM_EXECUTIVE_JOURNAL", "").strip()
    if not raw:
        return Journal(None)
    path = pathlib.Path(raw)
    path.parent.mkdir(parents=True, exist_ok=True)
    return Journal(path)
