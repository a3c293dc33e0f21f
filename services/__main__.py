"""``python -m services`` (alias ``autochem``): run the system locally from compose.yaml.

    python -m services up                      # every service; Ctrl-C stops them all
    python -m services up --only heartbeat     # one service and what it depends on
    python -m services up --port 17447         # the router on another port
    python -m services demo                    # start, exercise, stop, and show the recording
    python -m services ps                      # which services are alive; the launcher's health watch
"""

from __future__ import annotations

import argparse
import os
import pathlib
import signal
import sys
import threading

from services.health_watch import WatchConfig, WatchConfigError, ps_lines
from services.launcher import COMPOSE, ROUTER_PORT, ComposeError, Launcher
from services.runtime.service import on_signals


def _up(args: argparse.Namespace) -> int:
    try:
        launcher = Launcher(args.file, port=args.port, only=args.only or (), watch=WatchConfig.from_env(os.environ))
    except (ComposeError, WatchConfigError) as exc:
        print(f"autochem: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        launcher.start()
        launcher.wait_all_healthy()
    except (RuntimeError, KeyboardInterrupt) as exc:
        print(f"autochem: {exc or 'interrupted'}; stopping", file=sys.stderr)
        launcher.stop()
        return 1
    on_signals(stop.set)
    print(f"autochem: {len(launcher.order)} services healthy ({', '.join(launcher.order)}); Ctrl-C stops them",
          flush=True)
    launcher.watch(stop)
    codes = launcher.stop()
    print("autochem: stopped " + ", ".join(f"{n}={c}" for n, c in codes.items()), flush=True)
    return 0


def _interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def _ps(args: argparse.Namespace) -> int:
    from services.runtime.bus import Bus, BusUnavailable
    from services.runtime.config import BusConfig

    env = dict(os.environ)
    env.setdefault("AUTOCHEM_ZENOH_ENDPOINT", f"tcp/127.0.0.1:{args.port}")
    env.setdefault("AUTOCHEM_CONNECT_TIMEOUT_S", "3")
    try:
        bus = Bus.open(BusConfig.from_env("ps", env))
    except BusUnavailable as exc:
        print(f"autochem: {exc}", file=sys.stderr)
        return 1
    from services.launcher_status import query_status

    with bus:
        alive = bus.alive_services()
        watched = query_status(bus)
    print("\n".join(ps_lines(alive, watched)))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from services.demo import run_demo

    return run_demo(args.file, port=args.port, seconds=args.seconds, data_dir=args.data_dir)


def _common_options(ap: argparse.ArgumentParser, file_default: object, port_default: object) -> None:
    ap.add_argument("--file", type=pathlib.Path, default=file_default, help="compose file (default: the project's)")
    ap.add_argument("--port", type=int, default=port_default, help=f"local router port (default {ROUTER_PORT})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services", description="run autochem locally from compose.yaml")
    _common_options(ap, COMPOSE, ROUTER_PORT)
    # the same options after the sub-command (`up --port 17447`); there they default to "not given"
    common = argparse.ArgumentParser(add_help=False)
    _common_options(common, argparse.SUPPRESS, argparse.SUPPRESS)
    sub = ap.add_subparsers(dest="cmd", required=True)
    up = sub.add_parser("up", parents=[common], help="start the services; Ctrl-C stops them")
    up.add_argument("--only", type=lambda s: [x for x in s.split(",") if x], help="comma-separated services")
    sub.add_parser("ps", parents=[common], help="list the services alive on the bus")
    demo = sub.add_parser("demo", parents=[common], help="start the system, exercise it, stop it and show the recording")
    demo.add_argument("--seconds", type=float, default=5.0, help="how long to run (default 5)")
    demo.add_argument("--data-dir", type=pathlib.Path, default=None, help="where recordings go (default ./recordings)")
    args = ap.parse_args(argv)
    return {"up": _up, "ps": _ps, "demo": _demo}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
