"""``autochem up``: every service of compose.yaml as local processes, until Ctrl-C."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from services.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from services.health_watch import WatchConfig, WatchConfigError
from services.launcher import ROUTER_PORT, ComposeError, Launcher
from services.runtime.service import on_signals

DESCRIPTION = "Start the services of compose.yaml as local processes, each once its dependencies are healthy; " \
    "Ctrl-C (or SIGTERM) stops them all."
EXIT_CODES = ((EXIT_OK, "stopped cleanly"), (EXIT_FAILED, "a service did not become healthy"),
              (EXIT_USAGE, "bad usage, a bad compose file or an unknown service"))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--only", type=lambda s: [x for x in s.split(",") if x], metavar="SVC[,SVC...]",
                    help="start just these services and what they depend on")


def _interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    try:
        launcher = Launcher(args.file, port=args.port or ROUTER_PORT, only=args.only or (),
                            publish_host=os.environ.get("AUTOCHEM_ROUTER_PUBLISH", "127.0.0.1"),
                            watch=WatchConfig.from_env(os.environ))
    except (ComposeError, WatchConfigError) as exc:
        print(f"autochem up: {exc}", file=sys.stderr)
        return EXIT_USAGE
    stop = threading.Event()
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        launcher.start()
        launcher.wait_all_healthy()
    except (RuntimeError, KeyboardInterrupt) as exc:
        print(f"autochem up: {exc or 'interrupted'}; stopping", file=sys.stderr)
        launcher.stop()
        return EXIT_FAILED
    on_signals(stop.set)
    print(f"autochem: {len(launcher.order)} services healthy ({', '.join(launcher.order)}); Ctrl-C stops them",
          flush=True)
    launcher.watch(stop)
    codes = launcher.stop()
    print("autochem: stopped " + ", ".join(f"{n}={c}" for n, c in codes.items()), flush=True)
    return EXIT_OK
