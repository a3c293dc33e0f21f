"""bench/llm.py end to end on a few samples: every split of bench/llm_data/ is wired, and the JSON and the
Markdown table name them."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

from bench.llm import SPLITS


def test_the_benchmark_runs_every_split(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "llm.json"
    subprocess.run([sys.executable, "-m", "bench.llm", "--seeds", "0-0", "--per-split", "2", "--backends", "parser",
                    "--out", str(out)], check=True, capture_output=True, timeout=240)
    summary = json.loads(out.read_text())["summary"]
    assert summary["splits"] == list(SPLITS) == ["iid", "heldout", "novel", "indirect", "passive", "notebook", "sop",
                                                 "chatty", "structures", "blind"]
    row = summary["backends"]["parser"]
    assert all(0.0 <= row[k] <= 1.0 for k in ("xdl_exact_iid", "xdl_exact_novel_verbs", "xdl_exact_indirect",
                                              "xdl_exact_structures", "xdl_exact_blind"))
    table = out.with_suffix(".md").read_text()
    assert "| parser |" in table and "structures (dev)" in table and "blind (test)" in table
