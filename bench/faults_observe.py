"""What ``bench/faults.py`` watches: the executive's events, the arm's joints, the services' liveliness
and the sim's log, all timed on this machine's monotonic clock (the one every process shares).

The run's start on that clock is the earliest (arrival - ``elapsed_s``) of its progress events, so
that a report's ``elapsed_s`` places its end on the same clock as the fault.
"""

from __future__ import annotations

import io
import pathlib
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import msgspec

from recorder.mcapio import Scan
from schemas import sim
from schemas.executive import FINAL, PROGRESS, REPORT, RUN, RunProgress, RunRef, RunReport, RunRequest
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig
from services.runtime.watch import AliveWatch

STILL_RAD_S = 0.01
STILL_FOR_S = 0.5
SIM_STOP_LINE = "went away: the arm, the pump and the hotplate are stopped"
EventKey = tuple[str, int, str, float]  # (run id, step, phase, elapsed s)


def event_key(e: RunProgress) -> EventKey:
    return (e.run_id, e.step, e.phase, round(e.elapsed_s, 4))


class LogSink(io.StringIO):
    """The launcher's output (its ``out``): the last lines kept, the sim's stop lines timed."""

    def __init__(self) -> None:
        super().__init__()
        self.lock = threading.Lock()
        self.sim_stops: list[float] = []
        self.tail: list[str] = []

    def write(self, text: str) -> int:
        now = time.monotonic()
        with self.lock:
            for line in text.splitlines():
                if line.startswith("sim") and SIM_STOP_LINE in line:
                    self.sim_stops.append(now)
                self.tail.append(line)
            del self.tail[:-400]
        return len(text)


@dataclass
class RunHandle:
    run_id: str
    cv: threading.Condition
    events: list[tuple[float, RunProgress]] = field(default_factory=list)
    final: RunReport | None = None

    @property
    def start_mono(self) -> float:
        with self.cv:
            return min((t - e.elapsed_s for t, e in self.events), default=time.monotonic())

    def wait_phase(self, phase: str, timeout_s: float) -> bool:
        with self.cv:
            return self.cv.wait_for(lambda: any(e.phase == phase for _, e in self.events) or self.final is not None,
                                    timeout_s) and any(e.phase == phase for _, e in self.events)

    def wait_final(self, timeout_s: float) -> RunReport | None:
        with self.cv:
            self.cv.wait_for(lambda: self.final is not None, timeout_s)
            return self.final


class Observer:
    """The operator's view of the system under test. Use as a context manager."""

    @staticmethod
    def log_sink() -> LogSink:
        return LogSink()

    def __init__(self, cfg: BusConfig, log: LogSink) -> None:
        self.bus = Bus.open(cfg)
        self.log = log
        self.cv = threading.Condition()
        self.runs: dict[str, RunHandle] = {}
        self.joints: list[tuple[float, float]] = []  # (arrival, largest |joint velocity|)
        self.fault_at: float | None = None
        self.watch = AliveWatch(self.bus)
        self.bus.subscribe(PROGRESS, self._on_progress)
        self.bus.subscribe(FINAL, self._on_final)
        self.bus.subscribe(sim.JOINTS, self._on_joints)

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.bus.close()

    def _handle(self, run_id: str) -> RunHandle:
        with self.cv:
            return self.runs.setdefault(run_id, RunHandle(run_id, self.cv))

    def _on_progress(self, e: RunProgress) -> None:
        h = self._handle(e.run_id)
        with self.cv:
            h.events.append((time.monotonic(), e))
            self.cv.notify_all()

    def _on_final(self, r: RunReport) -> None:
        h = self._handle(r.run_id)
        with self.cv:
            h.final = r
            self.cv.notify_all()

    def _on_joints(self, js: Any) -> None:
        v = max((abs(x) for x in js.velocity_rad_s), default=0.0)
        with self.cv:
            self.joints.append((time.monotonic(), v))
            del self.joints[:-5000]

    def start(self, text: str, timeout_s: float = 60.0) -> RunHandle:
        """Start a run, retrying while the executive is not (yet) there."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                acc = self.bus.call(RUN, RunRequest(text=text), timeout_s=10)
                return self._handle(acc.run_id)
            except RpcError as exc:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"could not start a run: {exc}") from None
                time.sleep(0.5)

    def report(self, run_id: str, timeout_s: float) -> RunReport | None:
        """The executive's report of ``run_id`` once it is final (None: none came in ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                rep: RunReport = self.bus.call(REPORT, RunRef(run_id=run_id), timeout_s=5)
                if rep.status != "running":
                    return rep
            except RpcError:
                pass
            time.sleep(0.5)
        return None

    def mark_fault(self, t: float) -> None:
        self.fault_at = t

    def events_before_fault(self, run_id: str) -> list[EventKey]:
        h = self._handle(run_id)
        with self.cv:
            at = self.fault_at if self.fault_at is not None else float("inf")
            return [event_key(e) for t, e in h.events if t < at]

    def arm_moving(self) -> bool:
        with self.cv:
            return bool(self.joints) and self.joints[-1][1] > STILL_RAD_S

    def arm_stopped_after(self, t_fault: float, window_s: float, *, via_log: bool) -> float | None:
        """When the arm came to rest after the fault: the first joint sample of the still run that lasts to
        the end of ``window_s`` (at least STILL_FOR_S of samples); with ``via_log`` (no stream through a
        dead router), when the sim's log said it stopped the arm."""
        time.sleep(window_s)  # the window is the measurement: samples are judged once it has passed
        if via_log:
            with self.log.lock:
                return next((t for t in self.log.sim_stops if t >= t_fault), None)
        with self.cv:
            after = [(t, v) for t, v in self.joints if t >= t_fault]
        if not after or after[-1][1] > STILL_RAD_S:
            return None
        k = len(after) - 1
        while k > 0 and after[k - 1][1] <= STILL_RAD_S:
            k -= 1
        return after[k][0] if after[-1][0] - after[k][0] >= STILL_FOR_S else None

    def wait_all_back(self, names: Iterable[str], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for n in names:
            if not self.watch.wait_alive(n, max(deadline - time.monotonic(), 0.0)):
                raise RuntimeError(f"{n} did not come back within {timeout_s:g} s")


def recorded_progress(folder: pathlib.Path) -> set[EventKey]:
    """Every executive progress event in the MCAP files under ``folder`` (cut files read to their cut)."""
    out: set[EventKey] = set()
    for path in sorted(folder.glob("*.mcap")):
        for s in Scan(str(path)).samples():
            if s.key.endswith("/executive/event/progress") and s.kind == "put":
                try:
                    out.add(event_key(msgspec.json.decode(s.payload, type=RunProgress)))
                except msgspec.DecodeError:
                    continue
    return out
