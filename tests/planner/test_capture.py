"""services/planner/capture.py: failed requests are kept when asked, read back typed, never raised."""

from __future__ import annotations

from pathlib import Path

import pytest

from schemas.base import Error
from schemas.planner import MoveGoal, PlanRequest
from services.planner import capture
from services.planner.scenes import START_CONFIGS, random_scene

CORPORA = sorted((Path(__file__).resolve().parents[2] / "bench" / "corpus").glob("*.jsonl"))


def _request() -> PlanRequest:
    world, _, tool = random_scene("move", 0)
    return PlanRequest(world=world, goal=MoveGoal(object_id="nothing_here", cell="G1"), tool=tool,
                       q_start_rad=START_CONFIGS["park"])


def test_a_failed_request_is_appended_only_when_a_file_is_named(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from services.planner.planner import plan

    req = _request()
    monkeypatch.delenv(capture.CAPTURE_ENV, raising=False)
    assert isinstance(plan(req), Error)  # an unknown object: refused, nothing written anywhere
    path = tmp_path / "failed.jsonl"
    monkeypatch.setenv(capture.CAPTURE_ENV, str(path))
    err = plan(req)
    assert isinstance(err, Error) and err.code == "unknown_object"
    (got,) = capture.load_corpus(path)
    assert got.request == req and got.error == err


def test_an_unwritable_file_does_not_change_the_answer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from services.planner.planner import plan

    monkeypatch.setenv(capture.CAPTURE_ENV, str(tmp_path / "no" / "such" / "dir" / "f.jsonl"))
    assert isinstance(plan(_request()), Error)


def test_a_bad_line_is_named_and_the_shipped_corpus_loads(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"request": 1}\n')
    with pytest.raises(ValueError, match="bad.jsonl:1"):
        capture.load_corpus(bad)
    assert len(CORPORA) >= 2
    for path in CORPORA:
        corpus = capture.load_corpus(path)
        assert len(corpus) >= 5 and all(c.source and c.error.message for c in corpus)


def test_the_corpus_benchmark_counts_a_time_out_as_a_failure(tmp_path: Path) -> None:
    import json

    from bench import plan_corpus

    out = tmp_path / "c.json"
    assert plan_corpus.main(["--seeds", "0-0", "--only", "1", "--budget-s", "0.3", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["summary"]["runs"] == 1 and doc["summary"]["failures"] == 1
    assert doc["runs"][0]["error"].startswith("[timeout]")
