"""The executive's bus shell: ``executive/rpc/run`` starts a run (one at a time: one arm), its
progress and final report go out as events, ``cancel`` stops it, ``report`` returns it.

    python -m services.executive
    zenoh --mode client --connect tcp/127.0.0.1:7447 get -s lab/executive/rpc/run \
        -v '{"text": "stir beaker_A for 10 s"}' --decoder json

A report whose ``clarification`` offers readings ("did you mean: Transfer 4 mL from vial_A to vial_C?") is
answered with one more run request carrying the chosen one: ``{"text": ..., "reading": <a candidate>}``.
"""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

from schemas.base import Error, Message
from schemas.executive import (
    CANCEL,
    FINAL,
    PROGRESS,
    REPORT,
    RUN,
    CancelReply,
    RunAccepted,
    RunProgress,
    RunRef,
    RunReport,
    RunRequest,
)
from schemas.llm import Reading
from schemas.perception import WorldState
from schemas.planner import Goal
from services.executive.adapters import BusLanguage, BusPerception, BusPlanner, BusSkills
from services.executive.notebook import Notebook
from services.executive.ports import Joints, Lab, Language, Perception, Planner, Skills
from services.executive.workflow import Workflow
from services.runtime import ServiceContext, ServiceError

MAX_REPORTS = 100


@dataclass
class Ports:
    language: Language
    perception: Perception
    planner: Planner
    skills: Skills
    lab: Lab


@dataclass
class Runs:
    """The runs this executive knows: at most one running, the last MAX_REPORTS reports kept."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    running: str | None = None
    cancels: dict[str, threading.Event] = field(default_factory=dict)
    reports: dict[str, RunReport] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)


class Executive:
    """Runs workflows on a thread each and publishes their events; thread-safe."""

    def __init__(self, ports: Ports, publish_progress: Callable[[RunProgress], None],
                 publish_report: Callable[[RunReport], None]) -> None:
        self.ports = ports
        self._progress = publish_progress
        self._report = publish_report
        self.runs = Runs()

    def start(self, req: RunRequest) -> RunAccepted:
        if not req.text.strip():
            raise ServiceError(Error(code="invalid_request", field="text", message="the instruction is empty"))
        run_id = uuid.uuid4().hex[:10]
        with self.runs.lock:
            if self.runs.running is not None:
                raise ServiceError(Error(code="invalid_request",
                                         message=f"run {self.runs.running} is still running; cancel it or wait"))
            self.runs.running = run_id
            self.runs.cancels[run_id] = threading.Event()
            self.runs.texts[run_id] = req.text
        threading.Thread(target=self._run, args=(run_id, req.text, req.reading), name=f"run:{run_id}",
                         daemon=True).start()
        return RunAccepted(run_id=run_id)

    def _run(self, run_id: str, text: str, reading: Reading | None = None) -> None:
        p = self.ports
        wf = Workflow(run_id, language=p.language, perception=p.perception, planner=p.planner, skills=p.skills,
                      lab=p.lab, progress=self._progress, cancel=self.runs.cancels[run_id])
        try:
            report = wf.run(text, reading)
        except Exception as exc:  # a bug in the core must still end the run with a report
            report = RunReport(run_id=run_id, text=text, status="failed", moved=wf.moved,
                               error=Error(code="internal", message=f"{type(exc).__name__}: {exc}"))
        with self.runs.lock:
            self.runs.reports[run_id] = report
            self.runs.running = None
            while len(self.runs.reports) > MAX_REPORTS:
                self.runs.reports.pop(next(iter(self.runs.reports)))
        self._report(report)

    def cancel(self, ref: RunRef) -> CancelReply:
        with self.runs.lock:
            ev = self.runs.cancels.get(ref.run_id)
            running = self.runs.running == ref.run_id
        if ev is None:
            raise ServiceError(Error(code="invalid_request", field="run_id", message=f"no run {ref.run_id!r}"))
        if not running:
            return CancelReply(run_id=ref.run_id, cancelled=False, detail="the run had already ended")
        ev.set()
        self.ports.skills.stop()  # stop a motion in flight now, not at the next phase
        return CancelReply(run_id=ref.run_id, cancelled=True, detail="the arm is stopped; the report follows")

    def report(self, ref: RunRef) -> RunReport:
        with self.runs.lock:
            rep = self.runs.reports.get(ref.run_id)
            text = self.runs.texts.get(ref.run_id)
        if rep is not None:
            return rep
        if text is None:
            raise ServiceError(Error(code="invalid_request", field="run_id", message=f"no run {ref.run_id!r}"))
        return RunReport(run_id=ref.run_id, text=text, status="running")


PlanRequestBuilder = Callable[[WorldState, Goal, str, Joints, int], Message]


def bus_ports(ctx: ServiceContext, to_plan_request: PlanRequestBuilder, notebook: Notebook) -> Ports:
    bus = ctx.bus
    return Ports(language=BusLanguage(bus), perception=BusPerception(bus),
                 planner=BusPlanner(bus, to_plan_request), skills=BusSkills(bus), lab=notebook)


def wire(ctx: ServiceContext, ports: Ports) -> Executive:
    """Serve the executive's rpcs on ``ctx.bus`` with ``ports``."""
    progress, final = ctx.bus.publisher(PROGRESS), ctx.bus.publisher(FINAL)
    ex = Executive(ports, lambda m: progress.put(m, request_id=m.run_id), lambda r: final.put(r, request_id=r.run_id))
    ctx.bus.serve(RUN, ex.start)
    ctx.bus.serve(CANCEL, ex.cancel)
    ctx.bus.serve(REPORT, ex.report)
    return ex
