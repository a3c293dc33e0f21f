"""``autochem demo``: start the system, run the demo's sentences, stop, show the recording."""

from __future__ import annotations

import argparse
import pathlib
import sys

from services.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from services.demo import run_demo
from services.launcher import ROUTER_PORT, ComposeError

DESCRIPTION = "Start every service, run the default sentence and two that are refused, stop, and show what the " \
    "recorder wrote."
EXIT_CODES = ((EXIT_OK, "every run ended as expected"),
              (EXIT_FAILED, "a service did not become healthy or a run did not end as expected"),
              (EXIT_USAGE, "bad usage or a bad compose file"))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--seconds", type=float, default=5.0, help="how long to watch the heartbeat at the end (default 5)")
    ap.add_argument("--data-dir", type=pathlib.Path, default=None, help="where recordings go (default ./recordings)")


def run(args: argparse.Namespace) -> int:
    try:
        return run_demo(args.file, port=args.port or ROUTER_PORT, seconds=args.seconds, data_dir=args.data_dir)
    except ComposeError as exc:
        print(f"autochem demo: {exc}", file=sys.stderr)
        return EXIT_USAGE
