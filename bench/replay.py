"""How faithfully ``python -m recorder play`` reproduces a recording's timing.

    python bench/replay.py --seeds 0-4 --messages 80 --rates 1,2 --out out/replay.json

One run per seed and rate, all real processes on loopback: a router, ``python -m recorder play``
of a seeded recording (``--messages`` samples, gaps drawn uniformly from 5-40 ms, alternating a
small JSON telemetry key and a 2 kB raw key) under ``--prefix replay``, and a subscriber in this
process stamping each arrival with the monotonic clock. Reported per run: the error of every
inter-arrival gap against the recorded gap divided by the rate (median, p95, max, in ms) and the
drift (the median offset of the last ten messages from where the schedule puts them, against the
first ten's). A run whose player fails or whose messages do not all arrive within the recording's
length plus ``--grace-s`` counts as a failure, with what arrived.

Arrival timing includes this machine's scheduling: on the 2-core machine a busy neighbour shows up
as a p95 of tens of ms while the median stays under 1 ms (the player schedules every message from
the start, so a late one does not delay the rest).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.common import parse_seeds, percentile, write_report  # noqa: E402

T0_NS = 1_800_000_000_000_000_000
KEYS = ("lab/heartbeat/state/beat", "lab/test/raw")


def make_recording(path: Path, n: int = 80, seed: int = 3) -> list[tuple[int, str, bytes]]:
    """Write n samples with seeded irregular gaps of 5-40 ms, alternating ``KEYS``, to an MCAP file
    at ``path``; returns (log_ns, key, payload) in order. The raw samples carry ``{"i": i}`` as
    their attachment."""
    from recorder.mcapio import McapSink

    rng = random.Random(seed)
    sink = McapSink(str(path), root="lab")
    t = T0_NS
    out = []
    for i in range(n):
        key = KEYS[i % 2]
        if key.endswith("raw"):
            payload = bytes([i % 256]) * 2000
            sink.write(key, "image/raw;rgb8", payload, json.dumps({"i": i}).encode(), t)
        else:
            payload = json.dumps({"seq": i, "wall_time_ns": t}).encode()
            sink.write(key, "application/json;Heartbeat@1", payload, None, t)
        out.append((t, key, payload))
        t += int(rng.uniform(5e-3, 40e-3) * 1e9)
    sink.close()
    return out


def timing(rec_ns: list[int], got_ns: list[int], rate: float) -> dict[str, float]:
    """Gap errors (ms) of arrivals ``got_ns`` against recorded stamps ``rec_ns`` played at ``rate``,
    and the drift (ms) of the last ten arrivals' offset from schedule against the first ten's."""
    rec = np.asarray(rec_ns, dtype=np.float64)
    got = np.asarray(got_ns, dtype=np.float64)
    err = np.abs(np.diff(got) - np.diff(rec) / rate) / 1e6
    offset = ((got - got[0]) - (rec - rec[0]) / rate) / 1e6
    k = min(10, max(1, len(offset) // 2))
    return {"gap_err_median_ms": float(np.median(err)), "gap_err_p95_ms": float(np.percentile(err, 95)),
            "gap_err_max_ms": float(err.max()),
            "drift_ms": float(abs(np.median(offset[-k:]) - np.median(offset[:k])))}


def run_one(seed: int, n: int, rate: float, grace_s: float, workdir: Path) -> dict[str, Any]:
    import subprocess

    import zenoh

    from services.runtime.config import BusConfig, zenoh_config
    from services.runtime.local import start_router, stop_process

    path = workdir / f"seed{seed}_rate{rate:g}.mcap"
    rec = make_recording(path, n=n, seed=seed)
    row: dict[str, Any] = {"seed": seed, "rate": rate, "messages": n, "received": 0, "failed": False, "note": ""}
    router = start_router()
    endpoint = f"tcp/127.0.0.1:{router.port}"
    got: list[int] = []
    lock = threading.Lock()

    def on_sample(_s: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        with lock:
            got.append(t)

    session = zenoh.open(zenoh_config(BusConfig(service="bench_replay", endpoint=endpoint)))
    try:
        sub = session.declare_subscriber("replay/**", on_sample)
        env = {**{k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")},
               "AUTOCHEM_ZENOH_ENDPOINT": endpoint, "AUTOCHEM_CONNECT_TIMEOUT_S": "10"}
        length_s = (rec[-1][0] - rec[0][0]) / 1e9 / rate
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "recorder", "play", str(path), "--prefix", "replay",
                               "--rate", str(rate)], cwd=REPO, env=env, capture_output=True, text=True,
                              timeout=length_s + grace_s + 30)
        while len(got) < n and time.monotonic() - t0 < length_s + grace_s:
            time.sleep(0.01)
        sub.undeclare()
        with lock:
            arrivals = list(got)
        row["received"] = len(arrivals)
        row["player_summary"] = (proc.stderr.strip().splitlines() or [""])[-1]
        if proc.returncode != 0:
            row.update(failed=True, note=f"player rc {proc.returncode}: {proc.stderr.strip()[-300:]}")
        elif len(arrivals) < n:
            row.update(failed=True, note=f"{n - len(arrivals)} of {n} messages did not arrive")
        else:
            row.update({k: round(v, 3) for k, v in timing([t for t, _, _ in rec], arrivals, rate).items()})
    except subprocess.TimeoutExpired:
        row.update(failed=True, note="player timed out")
    finally:
        session.close()
        stop_process(router.proc)
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-4", help="inclusive seed range, e.g. 0-4 (default)")
    ap.add_argument("--messages", type=int, default=80, help="samples per recording (default 80)")
    ap.add_argument("--rates", default="1,2", help="comma-separated playback rates (default 1,2)")
    ap.add_argument("--grace-s", type=float, default=5.0, help="wait beyond the recording's length")
    ap.add_argument("--out", required=True, help="the JSON results file")
    args = ap.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
        rates = [float(r) for r in args.rates.split(",")]
    except ValueError as exc:
        ap.error(str(exc))
    if args.messages < 12 or any(r <= 0 for r in rates):
        ap.error("--messages must be >= 12 and every rate > 0")
    import tempfile

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_replay_") as tmp:
        for rate in rates:
            for seed in seeds:
                row = run_one(seed, args.messages, rate, args.grace_s, Path(tmp))
                rows.append(row)
                print(f"rate {rate:g} seed {seed}: {json.dumps(row)}", file=sys.stderr, flush=True)
    summary: dict[str, Any] = {"runs": len(rows), "failures": sum(r["failed"] for r in rows), "per_rate": {}}
    table = []
    for rate in rates:
        ok = [r for r in rows if r["rate"] == rate and not r["failed"]]
        agg = {k: (max(r[k] for r in ok) if ok else None)
               for k in ("gap_err_median_ms", "gap_err_p95_ms", "gap_err_max_ms", "drift_ms")}
        agg["median_of_medians_ms"] = percentile([r["gap_err_median_ms"] for r in ok], 50) if ok else None
        agg["failures"] = sum(r["failed"] for r in rows if r["rate"] == rate)
        summary["per_rate"][f"{rate:g}"] = agg
    for r in rows:
        table.append([f"{r['rate']:g}", r["seed"], f"{r['received']}/{r['messages']}",
                      r.get("gap_err_median_ms", "-"), r.get("gap_err_p95_ms", "-"), r.get("gap_err_max_ms", "-"),
                      r.get("drift_ms", "-"), r["note"] or ("FAILED" if r["failed"] else "")])
    write_report(Path(args.out), summary=summary,
                 header=["rate", "seed", "arrived", "gap err median ms", "p95 ms", "max ms", "drift ms", "note"],
                 rows=table, title=f"Replay timing: {args.messages} samples, gaps 5-40 ms; failures "
                 f"{summary['failures']} of {len(rows)}", runs=rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
