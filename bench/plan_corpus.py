"""Replay captured plan requests that failed in a real run: does the planner solve them now?

    AUTOCHEM_PLANNER_CAPTURE=out/failed.jsonl python bench/end_to_end.py --mode sim ...   # capture
    python bench/plan_corpus.py --corpus bench/corpus/sim_home_start.jsonl --seeds 0-4 --out out/corpus.json

Each captured request (``services/planner/capture.py``: the World State, goal, tool and start the
run planned from, and the error it got) is planned again once per seed (the request's ``seed``
set to it), with the request's own time budget unless ``--budget-s`` is given. A failure is any
``Error`` (a time-out included) and is counted, never skipped; its time counts as measured.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.common import parse_seeds, write_report  # noqa: E402

DEFAULT_CORPUS = REPO / "bench" / "corpus" / "sim_park_start.jsonl"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--corpus", default=str(DEFAULT_CORPUS), help="a JSON-lines file of captured requests")
    ap.add_argument("--seeds", default="0-2", help="inclusive seed range, e.g. 0-4")
    ap.add_argument("--only", default="", help="replay only these 1-based entries, e.g. 1,3")
    ap.add_argument("--budget-s", type=float, default=0.0, help="override each request's time budget (0: keep)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    from schemas.base import Error
    from services.planner.capture import load_corpus
    from services.planner.planner import plan

    try:
        seeds = parse_seeds(a.seeds)
        corpus = load_corpus(a.corpus)
        only = {int(x) for x in a.only.split(",") if x.strip()}
    except (ValueError, OSError) as exc:
        ap.error(str(exc))
    if not corpus:
        ap.error(f"{a.corpus}: no captured requests")
    torch.set_num_threads(a.threads)
    runs: list[dict[str, Any]] = []
    for i, entry in enumerate(corpus, start=1):
        if only and i not in only:
            continue
        req = entry.request
        if a.budget_s > 0:
            req = msgspec.structs.replace(req, time_budget_s=a.budget_s)
        for seed in seeds:
            t0 = time.perf_counter()
            r = plan(msgspec.structs.replace(req, seed=seed))
            dt = time.perf_counter() - t0
            err = f"[{r.code}] {r.message}" if isinstance(r, Error) else ""
            runs.append({"entry": i, "source": entry.source, "goal": type(req.goal).__name__, "tool": req.tool,
                         "seed": seed, "ok": not err, "time_s": round(dt, 3), "error": err})
            print(f"entry {i} seed {seed}: {'FAILED' if err else 'ok'} {dt:.2f} s {err[:160]}",
                  file=sys.stderr, flush=True)
    rows = []
    per_entry = {}
    for i in sorted({r["entry"] for r in runs}):
        rs = [r for r in runs if r["entry"] == i]
        good = [r for r in rs if r["ok"]]
        per_entry[i] = {"solved": len(good), "runs": len(rs),
                        "median_s": statistics.median(r["time_s"] for r in rs)}
        first_err = next((r["error"] for r in rs if not r["ok"]), "")
        rows.append([i, rs[0]["source"] or "-", f"{rs[0]['goal']} / {rs[0]['tool'] or 'bare'}",
                     f"{len(good)}/{len(rs)}", f"{per_entry[i]['median_s']:.2f}", first_err[:120]])
    solved = sum(r["ok"] for r in runs)
    summary = {"runs": len(runs), "solved": solved, "failures": len(runs) - solved,
               "solved_rate": solved / len(runs) if runs else None, "per_entry": per_entry}
    write_report(Path(a.out), summary=summary, header=["entry", "captured in", "goal / tool", "solved", "median s",
                                                        "first failure"], rows=rows,
                 title=f"Captured requests re-planned: {solved}/{len(runs)} solved ({a.corpus}, seeds {a.seeds})",
                 config={"corpus": a.corpus, "seeds": a.seeds, "budget_s": a.budget_s, "threads": a.threads},
                 runs=runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
