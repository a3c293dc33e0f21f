"""The executive shell's logic: one run at a time, events, cancel and report, over fake ports."""

from __future__ import annotations

import pathlib
import threading

import pytest

from schemas.base import Error
from schemas.executive import RunProgress, RunRef, RunReport, RunRequest
from services.executive.journal import Journal, Started
from services.executive.ports import PortError
from services.executive.service import Executive, Ports
from services.runtime.abort import current_abort
from services.runtime.bus import ServiceError
from tests.executive.fakes import FakeLab, FakeLanguage, FakePerception, FakePlanner, FakeSkills
from tests.executive.test_workflow import CELLS, INVENTORY, SENTENCE
from tests.waits import wait_until


def executive(skills: FakeSkills) -> tuple[Executive, list[RunProgress], list[RunReport], threading.Event]:
    events: list[RunProgress] = []
    reports: list[RunReport] = []
    ended = threading.Event()
    ports = Ports(language=FakeLanguage(SENTENCE), perception=FakePerception(dict(CELLS)), planner=FakePlanner(),
                  skills=skills, lab=FakeLab(INVENTORY))
    ex = Executive(ports, events.append, lambda r: (reports.append(r), ended.set()))
    return ex, events, reports, ended


def test_a_run_reports_progress_and_one_final_report() -> None:
    ex, events, reports, ended = executive(FakeSkills())
    acc = ex.start(RunRequest(text="move the bottle to G4, ..."))
    assert ended.wait(5)
    assert len(reports) == 1 and reports[0].run_id == acc.run_id and reports[0].status == "succeeded"
    assert {e.run_id for e in events} == {acc.run_id} and events[-1].phase == "finish"
    assert ex.report(RunRef(run_id=acc.run_id)) == reports[0]


def test_one_run_at_a_time_and_cancel_stops_the_arm() -> None:
    gate = threading.Event()
    skills = FakeSkills(on_execute=lambda: gate.wait(5))
    ex, _, reports, ended = executive(skills)
    acc = ex.start(RunRequest(text="x"))
    with pytest.raises(ServiceError, match=f"run {acc.run_id} is still running"):
        ex.start(RunRequest(text="y"))
    assert ex.report(RunRef(run_id=acc.run_id)).status == "running"
    reply = ex.cancel(RunRef(run_id=acc.run_id))
    assert reply.cancelled and "stop" in skills.calls
    gate.set()
    assert ended.wait(5) and reports[0].status == "cancelled"
    assert not ex.cancel(RunRef(run_id=acc.run_id)).cancelled  # already over


def test_bad_requests_are_named() -> None:
    ex, *_ = executive(FakeSkills())
    with pytest.raises(ServiceError, match="the instruction is empty"):
        ex.start(RunRequest(text="  "))
    with pytest.raises(ServiceError, match="no run 'nope'"):
        ex.report(RunRef(run_id="nope"))
    with pytest.raises(ServiceError, match="no run 'nope'"):
        ex.cancel(RunRef(run_id="nope"))


def aborted_execute() -> None:
    """What an in-flight bus call does once the run's abort event is set: end ``cancelled``."""
    abort = current_abort()
    assert abort is not None, "the run's calls are not abortable"
    assert abort.wait(10), "the halt never set the run's abort event"
    raise PortError(Error(code="cancelled", message="the call was abandoned"))


def test_a_run_halts_naming_the_service_that_went_away_and_stops_the_arm() -> None:
    started = threading.Event()
    skills = FakeSkills(on_execute=lambda: (started.set(), aborted_execute()))
    ex, events, reports, ended = executive(skills)
    acc = ex.start(RunRequest(text="move the bottle to G4, ..."))
    assert started.wait(5)
    ex.lost("viz")  # not one the run needs: nothing happens
    assert not ended.wait(0.2)
    ex.lost("planner")
    assert ended.wait(5)
    rep = reports[0]
    assert rep.run_id == acc.run_id and rep.status == "failed"
    assert rep.error is not None and rep.error.code == "unavailable" and rep.error.service == "planner"
    assert "planner service went away" in rep.error.message and rep.error.step == rep.failed_step == 1
    assert rep.steps[0].status == "failed" and all(s.status == "not_started" for s in rep.steps[1:])
    wait_until(lambda: skills.calls.count("stop") >= 1, timeout_s=5, what="the halt's stop")
    assert events[-1].phase == "finish"
    assert ex.start(RunRequest(text="again")).run_id != acc.run_id  # the executive takes the next run


def test_a_run_is_journaled_and_a_restarted_executive_reports_it(tmp_path: pathlib.Path) -> None:
    journal = Journal(tmp_path / "executive.jsonl")
    events: list[RunProgress] = []
    ended = threading.Event()
    ports = Ports(language=FakeLanguage(SENTENCE), perception=FakePerception(dict(CELLS)), planner=FakePlanner(),
                  skills=FakeSkills(), lab=FakeLab(INVENTORY))
    ex = Executive(ports, events.append, lambda r: ended.set(), journal=journal)
    done = ex.start(RunRequest(text="move the bottle to G4, ..."))
    assert ended.wait(5)
    journal.append(Started(run_id="cut-short", text="stir beaker_A for 10 s"))  # then the process was killed
    again = Executive(ports, events.append, lambda r: None, journal=journal, recovered=journal.recover())
    assert again.report(RunRef(run_id=done.run_id)).status == "succeeded"
    cut = again.report(RunRef(run_id="cut-short"))
    assert cut.status == "failed" and cut.error is not None and "executive stopped during this run" in cut.error.message


def test_a_run_halted_by_losing_the_bus_names_the_router() -> None:
    started = threading.Event()
    skills = FakeSkills(on_execute=lambda: (started.set(), aborted_execute()))
    reports: list[RunReport] = []
    ended = threading.Event()
    ports = Ports(language=FakeLanguage(SENTENCE), perception=FakePerception(dict(CELLS)), planner=FakePlanner(),
                  skills=skills, lab=FakeLab(INVENTORY))
    ex = Executive(ports, lambda e: None, lambda r: (reports.append(r), ended.set()), connected=lambda: False)
    ex.start(RunRequest(text="move the bottle to G4, ..."))
    assert started.wait(5)
    for svc in ("llm", "planner", "skills"):  # every token goes at once when the link to the router does
        ex.lost(svc)
    assert ended.wait(5)
    err = reports[0].error
    assert err is not None and err.code == "unavailable" and err.service == "router"
    assert "lost its connection to the bus" in err.message
