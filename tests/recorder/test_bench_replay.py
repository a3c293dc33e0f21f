"""bench/replay.py: its timing measures on constructed arrivals, and one short real run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from bench import replay

REC = [0, 10_000_000, 30_000_000, 35_000_000, 75_000_000]  # gaps 10, 20, 5, 40 ms


def test_timing_is_zero_for_arrivals_on_schedule_at_either_rate() -> None:
    base = 123_456_789
    for rate in (1.0, 2.0):
        t = replay.timing(REC, [base + int(r / rate) for r in REC], rate)
        assert t["gap_err_max_ms"] == pytest.approx(0.0, abs=1e-6)
        assert t["drift_ms"] == pytest.approx(0.0, abs=1e-6)


def test_timing_names_an_unpaced_player_and_a_drifting_one() -> None:
    dumped = replay.timing(REC, [0, 1, 2, 3, 4], 1.0)  # everything at once
    assert dumped["gap_err_median_ms"] == pytest.approx(15.0, abs=1e-3)  # median of 10, 20, 5, 40
    late = replay.timing(REC, [r + i * 1_000_000 for i, r in enumerate(REC)], 1.0)  # 1 ms later each gap
    assert late["gap_err_max_ms"] == pytest.approx(1.0)
    assert late["drift_ms"] == pytest.approx(3.0)  # under 20 samples: the last two against the first two


def _one_short_run(tmp_path: Path) -> dict[str, Any]:
    out = tmp_path / "r.json"
    assert replay.main(["--seeds", "0-0", "--messages", "20", "--rates", "4", "--out", str(out)]) == 0
    doc: dict[str, Any] = json.loads(out.read_text())
    assert doc["summary"]["runs"] == 1 and doc["summary"]["failures"] == 0
    return doc


def test_one_short_run_writes_its_json_with_every_run_counted(tmp_path: Path) -> None:
    doc = _one_short_run(tmp_path)
    (run,) = doc["runs"]
    assert run["received"] == 20 and not run["failed"]
    assert 0.0 <= run["gap_err_median_ms"] <= run["gap_err_p95_ms"] <= run["gap_err_max_ms"] and run["drift_ms"] >= 0.0
    agg = doc["summary"]["per_rate"]["4"]
    assert agg["failures"] == 0 and agg["gap_err_max_ms"] == run["gap_err_max_ms"]  # the worst of the one run


@pytest.mark.timing
def test_one_short_run_is_paced_on_the_wall_clock(tmp_path: Path) -> None:
    """The arrival gaps of a real run: this machine's scheduling is in them, so a busy one can break it."""
    (run,) = _one_short_run(tmp_path)["runs"]
    assert run["gap_err_median_ms"] < 5.0


def test_bad_arguments_are_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        replay.main(["--seeds", "3-1", "--out", str(tmp_path / "x.json")])
    assert "end is before the start" in capsys.readouterr().err
