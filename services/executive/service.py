"""The executive's bus shell: ``executive/rpc/run`` starts a run (one at a time: one arm), its
progress and final report go out as events, ``cancel`` stops it, ``report`` returns it.

    python -m services.executive
    zenoh --mode client --connect tcp/127.0.0.1:7447 get -s lab/executive/rpc/run \
        -v '{"text": "stir beaker_A for 10 s"}' --decoder json

A run halts when a service it needs (``REQUIRES``) drops its liveliness token while it runs (the
service died, hung for one lease, or the router went): the in-flight call is abandoned, the skills
are told to stop, and the report, ``failed`` with an ``unavailable`` error naming the service,
goes out within two seconds of the fault (bench/faults.py measures it).

A report whose ``clarification`` offers readings ("did you mean: Transfer 4 mL from vial_A to vial_C?") is
answered with one more run request carrying the chosen one: ``{"text": ..., "reading": <a candidate>}``.
"""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec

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
from services.executive.journal import MAX_REPORTS, Journal, Recovered, Reported, Started
from services.executive.notebook import Notebook
from services.executive.ports import Joints, Lab, Language, Perception, Planner, Skills
from services.executive.workflow import Workflow
from services.runtime import ServiceContext, ServiceError
from services.runtime.abort import abortable
from services.runtime.watch import AliveWatch

REQUIRES: tuple[str, ...] = ("llm", "perception", "planner", "skills", "sim", "recorder")
"""The services a run needs: the ones it calls, and the recorder, so that no motion goes unrecorded."""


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
    faults: dict[str, Error] = field(default_factory=dict)
    reports: dict[str, RunReport] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)


class Executive:
    """Runs workflows on a thread each and publishes their events; thread-safe."""

    def __init__(self, ports: Ports, publish_progress: Callable[[RunProgress], None],
                 publish_report: Callable[[RunReport], None], watch: AliveWatch | None = None,
                 requires: tuple[str, ...] = REQUIRES, journal: Journal | None = None,
                 recovered: Recovered | None = None, connected: Callable[[], bool] = lambda: True) -> None:
        self.ports = ports
        self._progress = publish_progress
        self._report = publish_report
        self.runs = Runs()
        self.journal = journal or Journal(None)
        if recovered is not None:
            self.runs.reports.update(recovered.reports)
            self.runs.texts.update({k: r.text for k, r in recovered.reports.items()})
        self.requires = requires
        self.connected = connected
        if watch is not None:
            watch.on_lost(self.lost)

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
        self.journal.append(Started(run_id=run_id, text=req.text))
        threading.Thread(target=self._run, args=(run_id, req.text, req.reading), name=f"run:{run_id}",
                         daemon=True).start()
        return RunAccepted(run_id=run_id)

    def _run(self, run_id: str, text: str, reading: Reading | None = None) -> None:
        p = self.ports
        wf = Workflow(run_id, language=p.language, perception=p.perception, planner=p.planner, skills=p.skills,
                      lab=p.lab, progress=self._progress, cancel=self.runs.cancels[run_id])
        try:
            with abortable(self.runs.cancels[run_id]):
                report = wf.run(text, reading)
        except Exception as exc:  # a bug in the core must still end the run with a report
            report = RunReport(run_id=run_id, text=text, status="failed", moved=wf.moved,
                               error=Error(code="internal", message=f"{type(exc).__name__}: {exc}"))
        with self.runs.lock:
            fault = self.runs.faults.pop(run_id, None)
        if fault is not None:
            if not self.connected():  # every token went at once: it is this executive that lost the bus
                fault = Error(code="unavailable", service="router", message="this executive lost its connection to "
                              "the bus (the router went, or the executive was cut off): the run is halted")
            report = halted(report, fault)
        self.journal.append(Reported(report=report))
        with self.runs.lock:
            self.runs.reports[run_id] = report
            self.runs.running = None
            while len(self.runs.reports) > MAX_REPORTS:
                self.runs.reports.pop(next(iter(self.runs.reports)))
        self._report(report)

    def lost(self, service: str) -> None:
        """``service`` dropped its liveliness token: halt the running run if it needs it (on Zenoh's
        thread: only events are set here, the stop goes out on its own thread)."""
        if service not in self.requires:
            return
        with self.runs.lock:
            run_id = self.runs.running
            if run_id is None or run_id in self.runs.faults:
                return
            self.runs.faults[run_id] = Error(
                code="unavailable", service=service,
                message=f"the {service} service went away during the run (it stopped, hung or lost the router): "
                        "the run is halted and the arm told to stop")
            self.runs.cancels[run_id].set()
        if service != "skills":  # without the skills the sim stops the arm itself (it watches them)
            threading.Thread(target=self.ports.skills.stop, name="halt-stop", daemon=True).start()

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


def halted(report: RunReport, fault: Error) -> RunReport:
    """``report`` of a run a fault halted: failed with ``fault``, at the step that was running."""
    at = next((st for st in report.steps if st.status == "cancelled"), None)
    error = msgspec.structs.replace(fault, step=at.index if at is not None else None,
                                    message=f"step {at.index} ({at.operator}): {fault.message}" if at else fault.message)
    steps = tuple(msgspec.structs.replace(st, status="failed", error=error) if st is at else st for st in report.steps)
    return msgspec.structs.replace(report, status="failed", error=error, steps=steps,
                                   failed_step=at.index if at is not None else None)


PlanRequestBuilder = Callable[[WorldState, Goal, str, Joints, int], Message]


def bus_ports(ctx: ServiceContext, to_plan_request: PlanRequestBuilder, notebook: Notebook,
              watch: AliveWatch | None = None) -> Ports:
    bus = ctx.bus
    return Ports(language=BusLanguage(bus), perception=BusPerception(bus),
                 planner=BusPlanner(bus, to_plan_request), skills=BusSkills(bus, watch), lab=notebook)


def wire(ctx: ServiceContext, ports: Ports, watch: AliveWatch | None = None, journal: Journal | None = None,
         recovered: Recovered | None = None) -> Executive:
    """Serve the executive's rpcs on ``ctx.bus`` with ``ports``; with ``watch``, a run halts when a
    service it needs goes away; with ``journal``, what it commits is kept on disk (``recovered``: what
    the journal held at start)."""
    progress, final = ctx.bus.publisher(PROGRESS), ctx.bus.publisher(FINAL)
    ex = Executive(ports, lambda m: progress.put(m, request_id=m.run_id), lambda r: final.put(r, request_id=r.run_id),
                   watch, journal=journal, recovered=recovered, connected=ctx.bus.connected)
    ctx.bus.serve(RUN, ex.start)
    ctx.bus.serve(CANCEL, ex.cancel)
    ctx.bus.serve(REPORT, ex.report)
    return ex
