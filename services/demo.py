"""The main job on its embedded defaults: start the system, exercise it over the bus, stop, report.

Until the lab services land, the system is the router, the recorder and the heartbeat: the demo
checks that each is healthy, makes typed rpc calls and a command, lets the heartbeat run, stops
everything cleanly and prints what the recorder wrote (``python -m recorder info``).
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import threading
import time

from schemas.base import EchoRequest, Ping
from schemas.keys import HEARTBEAT, HEARTBEAT_CMD, HEARTBEAT_ECHO, HEARTBEAT_SAID, ping_route
from schemas.llm import GENERATE, GenerateRequest, InventoryItem
from services.launcher import Launcher
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig


def run_demo(compose: pathlib.Path, *, port: int, seconds: float, data_dir: pathlib.Path | None) -> int:
    launcher = Launcher(compose, port=port, data_dir=data_dir)
    with launcher:
        launcher.wait_all_healthy()
        print(f"demo: healthy: {', '.join(launcher.order)}", flush=True)
        cfg = BusConfig(service="executive", endpoint=f"tcp/127.0.0.1:{port}")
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
            if "llm" in launcher.order:
                _language(bus)
            bus.publish(HEARTBEAT_CMD, EchoRequest(text="hello from the demo"))
            said.wait(5)
            time.sleep(seconds)
        print(f"demo: received {len(beats)} heartbeats in {seconds:g} s; cmd/say answered: {said.is_set()}",
              flush=True)
        rec_dir = _recording_dir(launcher)
    if rec_dir is None:
        return 0
    recordings = sorted(rec_dir.glob("*.mcap"), key=lambda p: p.stat().st_mtime)
    if not recordings:
        print(f"demo: no recording found in {rec_dir}", file=sys.stderr)
        return 1
    print(f"demo: recording {recordings[-1]}:", flush=True)
    return subprocess.call([sys.executable, "-m", "recorder", "info", str(recordings[-1])], env=dict(os.environ))


DEMO_INVENTORY = (
    InventoryItem(id="beaker_A", kind="beaker", volume_ml=50.0, reagent="water"),
    InventoryItem(id="beaker_C", kind="beaker"),
    InventoryItem(id="flask_B", kind="flask"),
    InventoryItem(id="bottle_A", kind="bottle", volume_ml=100.0, reagent="ethanol"),
)
DEMO_SENTENCES = (
    "move the bottle to G4, then transfer 10 mL from beaker_A to flask_B, then stir flask_B for 10 s",
    "stir the empty beaker_C for 20 s",
    "transfer 5 mL from tube_Z to flask_B",
)


def _language(bus: Bus) -> None:
    """One good sentence and two bad ones through the language module: XDL, or the named refusal."""
    for text in DEMO_SENTENCES:
        t0 = time.perf_counter()
        reply = bus.call(GENERATE, GenerateRequest(text=text, inventory=DEMO_INVENTORY), timeout_s=60)
        ms = (time.perf_counter() - t0) * 1e3
        print(f"demo: llm: {text!r} ({ms:.0f} ms, backend {reply.backend})", flush=True)
        if reply.protocol is not None:
            for line in reply.protocol.xdl.splitlines():
                print(f"demo:     {line}", flush=True)
        else:
            why = reply.issues[0].message if reply.issues else (reply.error.message if reply.error else "?")
            print(f"demo:     refused before anything moves: {why}", flush=True)


def _recording_dir(launcher: Launcher) -> pathlib.Path | None:
    if "recorder" not in launcher.specs:
        return None
    rw = launcher.rewrite_for(launcher.specs["recorder"])
    return pathlib.Path(rw.volume_map[0][1]) if rw.volume_map else None
