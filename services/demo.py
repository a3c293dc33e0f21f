"""The main job on its embedded defaults: start the system, run an experiment from one sentence, stop, report.

The demo starts every service from ``compose.yaml``, checks that each is healthy, then sends the
executive the default sentence ("move bottle_A to G4, then transfer 10 mL from beaker_A to
flask_B, then stir flask_B for 10 s") and prints its progress and final report (the sim runs at
``AUTOCHEM_SIM_RTF``, 3x real time unless set), then two bad instructions, which are refused before
anything moves. It stops everything cleanly and prints what the recorder wrote.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import threading
import time

from schemas import executive as ex
from schemas import sim
from schemas.base import EchoRequest, Ping
from schemas.keys import HEARTBEAT, HEARTBEAT_CMD, HEARTBEAT_ECHO, HEARTBEAT_SAID, ping_route
from services.launcher import Launcher
from services.runtime.bus import Bus, RpcError


def run_demo(compose: pathlib.Path, *, port: int, seconds: float, data_dir: pathlib.Path | None) -> int:
    env = {"AUTOCHEM_SIM_RTF": os.environ.get("AUTOCHEM_SIM_RTF", "3")}
    launcher = Launcher(compose, port=port, data_dir=data_dir, env=env, health_timeout_s=180)
    failures = 0
    with launcher:
        launcher.wait_all_healthy()
        print(f"demo: healthy: {', '.join(launcher.order)}", flush=True)
        cfg = launcher.bus_config("executive")  # the demo drives the system as the executive does
        beats: list[int] = []
        said = threading.Event()
        with Bus.open(cfg) as bus:
            bus.subscribe(HEARTBEAT, lambda m: beats.append(m.seq))
            bus.subscribe(HEARTBEAT_SAID, lambda m: said.set())
            alive = bus.alive_services()
            for svc in launcher.order:
                check = launcher.specs[svc].healthcheck
                if svc == "router" or (check is not None and "--liveliness" in check.test):
                    print(f"demo: {svc}: {'alive' if svc in alive or svc == 'router' else 'NOT alive'}", flush=True)
                    continue
                t0 = time.perf_counter()
                try:
                    pong = bus.call(ping_route(svc), Ping(payload="demo"), timeout_s=5)
                except RpcError as exc:
                    print(f"demo: {svc} does not answer: {exc}", file=sys.stderr, flush=True)
                    return 1
                print(f"demo: ping {svc}: up {pong.uptime_s:.1f} s, round trip "
                      f"{(time.perf_counter() - t0) * 1e3:.1f} ms", flush=True)
            reply = bus.call(HEARTBEAT_ECHO, EchoRequest(text="ok ", repeat=3))
            print(f"demo: echo -> {reply.text!r} (seq {reply.seq})", flush=True)
            try:
                bus.call(HEARTBEAT_ECHO, EchoRequest(text="x", repeat=0))
            except RpcError as exc:
                print(f"demo: a bad request is refused with a typed error: {exc}", flush=True)
            if "executive" in launcher.order:
                failures = _experiments(bus)
                if failures:
                    print(f"demo: {failures} run(s) did not end as expected", file=sys.stderr, flush=True)
            bus.publish(HEARTBEAT_CMD, EchoRequest(text="hello from the demo"))
            said.wait(5)
            before = len(beats)
            time.sleep(seconds)
        print(f"demo: received {len(beats) - before} heartbeats in {seconds:g} s; cmd/say answered: {said.is_set()}",
              flush=True)
        rec_dir = _recording_dir(launcher)
    if rec_dir is None:
        return 1 if failures else 0
    recordings = sorted(rec_dir.glob("*.mcap"), key=lambda p: p.stat().st_mtime)
    if not recordings:
        print(f"demo: no recording found in {rec_dir}", file=sys.stderr)
        return 1
    print(f"demo: recording {recordings[-1]}:", flush=True)
    rc = subprocess.call([sys.executable, "-m", "recorder", "info", str(recordings[-1])], env=dict(os.environ))
    return rc or (1 if failures else 0)


DEMO_SENTENCES = (
    ("move bottle_A to G4, then transfer 10 mL from beaker_A to flask_B, then stir flask_B for 10 s", "succeeded"),
    ("stir the empty beaker_C for 20 s", "failed"),
    ("transfer 5 mL from tube_Z to flask_B", "failed"),
)


def _experiments(bus: Bus, timeout_s: float = 1200.0) -> int:
    """Each demo sentence through the executive, with its progress; returns how many did not end as
    expected (the good one succeeds, the bad ones fail before anything moves)."""
    bus.subscribe(ex.PROGRESS, lambda p: print(f"demo:   step {p.step} {p.phase:<11} {p.detail} ({p.elapsed_s:.0f} s)",
                                               flush=True))
    failures = 0
    for text, expected in DEMO_SENTENCES:
        print(f"demo: run {text!r}", flush=True)
        acc = bus.call(ex.RUN, ex.RunRequest(text=text), timeout_s=10)
        deadline = time.monotonic() + timeout_s
        while True:
            rep = bus.call(ex.REPORT, ex.RunRef(run_id=acc.run_id), timeout_s=10)
            if rep.status != "running" or time.monotonic() > deadline:
                break
            time.sleep(1.0)
        print(f"demo: {rep.status} in {rep.elapsed_s:.0f} s" + (f": {rep.error.message}" if rep.error else ""), flush=True)
        for st in rep.steps:
            pour = f", poured {st.pour.poured_g:.3f} g of {st.pour.target_g:.3f} g" if st.pour else ""
            print(f"demo:   {st.index}. {st.operator}: {st.status}, tool changes {list(st.tool_changes)}, "
                  f"{len(st.rearrangements)} rearrangement(s), planning {st.planning_time_s:.1f} s{pour}", flush=True)
        if rep.status != expected or (expected == "failed" and rep.moved):
            failures += 1
        bus.call(sim.RESET, sim.ResetRequest(seed=None), timeout_s=30)
    return failures


def _recording_dir(launcher: Launcher) -> pathlib.Path | None:
    if "recorder" not in launcher.specs:
        return None
    rw = launcher.rewrite_for(launcher.specs["recorder"])
    return pathlib.Path(rw.volume_map[0][1]) if rw.volume_map else None
