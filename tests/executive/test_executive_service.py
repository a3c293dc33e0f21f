"""The executive shell's logic: one run at a time, events, cancel and report, over fake ports."""

from __future__ import annotations

import threading

import pytest

from schemas.executive import RunProgress, RunRef, RunReport, RunRequest
from services.executive.service import Executive, Ports
from services.runtime.bus import ServiceError
from tests.executive.fakes import FakeLab, FakeLanguage, FakePerception, FakePlanner, FakeSkills
from tests.executive.test_workflow import CELLS, INVENTORY, SENTENCE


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
