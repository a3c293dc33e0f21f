"""The executive's journal: what it committed survives a kill, a torn last line costs only that line."""

from __future__ import annotations

import pathlib

from schemas.executive import PourOutcome, RunReport
from schemas.llm import Add, Transfer
from services.executive.journal import Journal, Reported, Started, StepDone, journal_from_env


def test_reports_steps_and_an_interrupted_run_come_back(tmp_path: pathlib.Path) -> None:
    j = Journal(tmp_path / "j.jsonl")
    j.append(Started(run_id="a", text="t1"))
    j.append(StepDone(manifest=(1, 100), step=Add(vessel="beaker_A", reagent="water", volume_ml=5.0)))
    j.append(Reported(report=RunReport(run_id="a", text="t1", status="succeeded")))
    j.append(StepDone(manifest=(2, 200), step=Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=2.0),
                      pour=PourOutcome(target_g=2.0, poured_g=1.98, error_g=-0.02)))
    j.append(Started(run_id="b", text="t2"))  # killed before its report
    rec = j.recover()
    assert rec.reports["a"].status == "succeeded"
    assert rec.reports["b"].status == "failed" and rec.reports["b"].error is not None
    assert rec.reports["b"].error.service == "executive"
    # only the latest reset's steps can still apply to the notebook
    assert [type(s.step).__name__ for s in rec.steps_since((2, 200))] == ["Transfer"]
    assert rec.steps_since((1, 100)) == []
    assert rec.steps[0].pour is not None and rec.steps[0].pour.poured_g == 1.98
    # the rewritten file gives the same back
    again = Journal(tmp_path / "j.jsonl").recover()
    assert again.reports == rec.reports and again.steps == rec.steps


def test_a_torn_line_is_skipped_and_the_rest_kept(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "j.jsonl"
    j = Journal(path)
    j.append(Reported(report=RunReport(run_id="a", text="t", status="succeeded")))
    with open(path, "ab") as f:
        f.write(b'{"type":"report","report":{"run_id":"b"')  # the kill cut this write short
    assert list(Journal(path).recover().reports) == ["a"]


def test_only_the_newest_reports_are_kept(tmp_path: pathlib.Path) -> None:
    j = Journal(tmp_path / "j.jsonl", keep_reports=3)
    for k in range(5):
        j.append(Reported(report=RunReport(run_id=f"r{k}", text="t", status="succeeded")))
    assert list(j.recover().reports) == ["r2", "r3", "r4"]
    assert len((tmp_path / "j.jsonl").read_text().splitlines()) == 3


def test_no_journal_without_the_variable(tmp_path: pathlib.Path) -> None:
    assert journal_from_env({}).path is None
    j = journal_from_env({"AUTOCHEM_EXECUTIVE_JOURNAL": str(tmp_path / "state" / "e.jsonl")})
    assert j.path is not None and j.path.parent.is_dir()
    assert j.recover().reports == {}
