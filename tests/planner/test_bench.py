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


def test_runs_split_over_cores_merge_into_one_summary(tmp_path: pathlib.Path) -> None:
    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, str(ROOT / "bench" / "planner.py"), *args], capture_output=True,
                              text=True, timeout=120, cwd=ROOT)

    for seeds in ("0", "1"):
        p = run("--seeds", seeds, "--tasks", "move", "--planners", "batched", "--particles", "64",
                "--out", str(tmp_path / f"s{seeds}.json"))
        assert p.returncode == 0, p.stderr
    p = run("--merge", str(tmp_path / "s0.json"), str(tmp_path / "s1.json"), "--out", str(tmp_path / "all.json"))
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "all.json").read_text())
    assert [t["seed"] for t in doc["trials"]] == [0, 1] and doc["summary"]["move"]["batched"]["n"] == 2
    assert [c["seeds"] for c in doc["config"]["merged_from"]] == ["0", "1"]
    assert "| move | batched | 2 |" in (tmp_path / "all.md").read_text()
    bad = run("--merge", str(tmp_path / "nothing.json"), "--out", str(tmp_path / "x.json"))
    assert bad.returncode != 0 and "nothing.json" in bad.stderr
