"""bench/planner.py runs and writes the summary the issue asks for."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_bench_writes_summary_for_both_planners(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "b.json"
    cmd = [
        sys.executable,
        str(ROOT / "bench" / "planner.py"),
        "--seeds",
        "0-1",
        "--tasks",
        "move",
        "--planners",
        "batched,sequential",
        "--particles",
        "64",
        "--out",
        str(out),
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    s = json.loads(out.read_text())["summary"]["move"]
    for planner in ("batched", "sequential"):
        row = s[planner]
        assert row["n"] == 2
        assert 0.0 <= row["success_rate"] <= 1.0
        assert row["median_s"] > 0 and row["p95_s"] >= row["median_s"]
        assert "max_tilt_deg" in row
    assert "| move | batched | 2 |" in p.stdout


def test_bench_rejects_unknown_task(tmp_path: pathlib.Path) -> None:
    cmd = [sys.executable, str(ROOT / "bench" / "planner.py"), "--tasks", "juggle", "--out", str(tmp_path / "x.json")]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert p.returncode != 0 and "transfer" in p.stderr
