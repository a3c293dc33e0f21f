"""``autochem ps``: the services whose liveliness token is on the bus."""

from __future__ import annotations

import argparse
import sys

from services.cli import EXIT_NO_ROUTER, EXIT_OK, EXIT_USAGE, bus_config
from services.health_watch import ps_lines
from services.launcher_status import query_status
from services.runtime.bus import Bus, BusUnavailable
from services.runtime.config import ConfigError

DESCRIPTION = "List the services alive on the bus (their liveliness tokens), one a line, and, while autochem up " \
    "runs, the launcher's health watch: restarts, failed checks, a service it gave up on."
EXIT_CODES = ((EXIT_OK, "listed (\"no service is alive\" included)"), (EXIT_USAGE, "bad usage or bad configuration"),
              (EXIT_NO_ROUTER, "no router answered"))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    del ap  # ps takes only the common options


def run(args: argparse.Namespace) -> int:
    try:
        bus = Bus.open(bus_config(args, "ps"))
    except ConfigError as exc:
        print(f"autochem ps: bad configuration: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BusUnavailable as exc:
        print(f"autochem ps: {exc}", file=sys.stderr)
        return EXIT_NO_ROUTER
    with bus:
        alive = bus.alive_services()
        watched = query_status(bus)
    print("\n".join(ps_lines(alive, watched)))
    return EXIT_OK
