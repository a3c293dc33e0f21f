"""Bus benchmark: rpc round trip and publish throughput through a loopback Zenoh router.

    python bench/bus.py --seeds 1-3 --out out/bench_bus.json
    python bench/bus.py --seeds 1-1 --rpc-calls 500 --sizes 1024,1048576 --test   # quick check

Each seed is one run: a router and an echo server (``services.heartbeat``) in their own
processes, and this process as the client. A subscriber process counts what arrives, so
throughput is what a second process actually received (publisher congestion control BLOCK).
Failures (a call that errors or times out, a message that never arrives) are counted, not
skipped. Writes JSON with a top-level ``summary`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import time
from typing import Any

import zenoh

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import parse_seeds, percentile, write_report  # noqa: E402
from schemas.base import EchoRequest  # noqa: E402
from schemas.keys import HEARTBEAT_ECHO  # noqa: E402
from services.runtime.bus import Bus, RpcError  # noqa: E402
from services.runtime.config import BusConfig, zenoh_config  # noqa: E402
from services.runtime.local import free_port, spawn_service, start_router, stop_process, wait_alive  # noqa: E402

BENCH_KEY = "lab/bench/state/blob"


def _count_role(endpoint: str, expect: int, timeout_s: float) -> None:
    """Child: count samples on BENCH_KEY until ``expect`` arrive or time runs out; print JSON."""
    cfg = BusConfig(service="bench", endpoint=endpoint)
    got = 0
    first = last = 0.0
    with zenoh.open(zenoh_config(cfg)) as s:
        ch = s.declare_subscriber(BENCH_KEY, zenoh.handlers.FifoChannel(1 << 16))
        print("ready", flush=True)
        deadline = time.monotonic() + timeout_s
        while got < expect and time.monotonic() < deadline:
            smp = ch.try_recv()
            if smp is None:
                time.sleep(0.0005)
                continue
            last = time.perf_counter()
            if got == 0:
                first = last
            got += 1
        ch.undeclare()
    print(json.dumps({"received": got, "span_s": last - first}), flush=True)


def bench_rpc(bus: Bus, n: int) -> dict[str, float]:
    lat_ms: list[float] = []
    failures = 0
    for i in range(n):
        t0 = time.perf_counter()
        try:
            bus.call(HEARTBEAT_ECHO, EchoRequest(text=str(i)), timeout_s=2.0)
        except RpcError:
            failures += 1
            lat_ms.append(2000.0)  # a failure counts at the time-out
            continue
        lat_ms.append((time.perf_counter() - t0) * 1e3)
    return {"n": n, "failures": failures, "p50_ms": statistics.median(lat_ms),
            "p99_ms": percentile(lat_ms, 99), "mean_ms": statistics.fmean(lat_ms)}


def bench_publish(endpoint: str, size: int, n: int, seed: int) -> dict[str, float]:
    child = subprocess.Popen([sys.executable, __file__, "--role", "count", "--endpoint", endpoint,
                              "--expect", str(n)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert child.stdout is not None
    if child.stdout.readline().strip() != "ready":
        raise RuntimeError("the counting subscriber did not start")
    payload = os.urandom(size) if seed < 0 else (bytes([seed % 251]) * size)
    with zenoh.open(zenoh_config(BusConfig(service="bench", endpoint=endpoint))) as s:
        pub = s.declare_publisher(BENCH_KEY, congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.3)  # let the subscription propagate through the router
        t0 = time.perf_counter()
        for _ in range(n):
            pub.put(payload)
        pub_s = time.perf_counter() - t0
        out, _ = child.communicate(timeout=120)
        pub.undeclare()
    res = json.loads(out.strip().splitlines()[-1])
    received = int(res["received"])
    span = max(float(res["span_s"]), pub_s, 1e-9)
    return {"size_b": size, "sent": n, "received": received, "lost": n - received,
            "msg_per_s": received / span, "mb_per_s": received * size / span / 1e6}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-3", help="inclusive seed range A-B: one run per seed")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "out" / "bench_bus.json")
    ap.add_argument("--rpc-calls", type=int, default=2000)
    ap.add_argument("--sizes", default="1024,1048576", help="payload sizes in bytes")
    ap.add_argument("--messages", default="50000,500", help="messages per size, same order as --sizes")
    ap.add_argument("--test", action="store_true", help="tiny run for the test suite")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    ap.add_argument("--expect", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == "count":
        _count_role(args.endpoint, args.expect, timeout_s=60)
        return 0
    sizes = [int(x) for x in args.sizes.split(",")]
    counts = [int(x) for x in args.messages.split(",")]
    if args.test:
        args.rpc_calls, counts = 50, [200, 5]
    if len(counts) != len(sizes):
        ap.error("--messages needs one count per --sizes entry")
    runs: list[dict[str, Any]] = []
    for seed in parse_seeds(args.seeds):
        router = start_router(free_port())
        server = spawn_service("services.heartbeat", router, env={"AUTOCHEM_HEARTBEAT_HZ": "1"})
        try:
            with Bus.open(BusConfig(service="executive", endpoint=router.endpoint)) as bus:
                wait_alive(bus, "heartbeat", server, timeout_s=20)
                bus.call(HEARTBEAT_ECHO, EchoRequest(text="warm-up"), timeout_s=5)
                rpc = bench_rpc(bus, args.rpc_calls)
            pubs = [bench_publish(router.endpoint, sz, n, seed) for sz, n in zip(sizes, counts, strict=True)]
        finally:
            stop_process(server)
            stop_process(router.proc)
        runs.append({"seed": seed, "rpc": rpc, "publish": pubs})
        print(f"seed {seed}: rpc p50 {rpc['p50_ms']:.3f} ms, " +
              ", ".join(f"{p['size_b']} B {p['msg_per_s']:.0f} msg/s" for p in pubs), file=sys.stderr)

    summary: dict[str, float] = {
        "rpc_p50_ms": statistics.median(r["rpc"]["p50_ms"] for r in runs),
        "rpc_p99_ms": max(r["rpc"]["p99_ms"] for r in runs),
        "rpc_failures": sum(r["rpc"]["failures"] for r in runs),
    }
    for i, sz in enumerate(sizes):
        label = f"{sz // 1024} KB" if sz < 1 << 20 else f"{sz // (1 << 20)} MB"
        summary[f"publish_{label.replace(' ', '')}_msg_per_s"] = statistics.median(
            r["publish"][i]["msg_per_s"] for r in runs)
        summary[f"publish_{label.replace(' ', '')}_mb_per_s"] = statistics.median(
            r["publish"][i]["mb_per_s"] for r in runs)
        summary[f"publish_{label.replace(' ', '')}_lost"] = sum(r["publish"][i]["lost"] for r in runs)
    rows = [["rpc round trip (client → router → service → back)", f"p50 {summary['rpc_p50_ms']:.3f} ms",
             f"p99 {summary['rpc_p99_ms']:.3f} ms", f"{summary['rpc_failures']} failed"]]
    for sz in sizes:
        lab = f"{sz // 1024}KB" if sz < 1 << 20 else f"{sz // (1 << 20)}MB"
        rows.append([f"publish {lab}, BLOCK, counted in a 2nd process",
                     f"{summary[f'publish_{lab}_msg_per_s']:.0f} msg/s",
                     f"{summary[f'publish_{lab}_mb_per_s']:.1f} MB/s", f"{summary[f'publish_{lab}_lost']} lost"])
    meta = {"seeds": args.seeds, "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "zenoh": zenoh.__version__ if hasattr(zenoh, "__version__") else "1.x"}
    write_report(args.out, summary=summary, runs=runs, meta=meta, header=["what", "figure", "tail", "failures"],
                 rows=rows, title=f"bus benchmark (seeds {args.seeds}, {os.cpu_count()} CPUs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
