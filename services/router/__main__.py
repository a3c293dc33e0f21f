"""Run a Zenoh router: ``python -m services.router``.

Environment: AUTOCHEM_ROUTER_LISTEN (default ``tcp/127.0.0.1:7447``; compose uses
``tcp/0.0.0.0:7447``). Multicast scouting and shared memory are off. Stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Sequence

import zenoh

from services.runtime.config import BusConfig, ConfigError, zenoh_config
from services.runtime.log import setup_logging
from services.runtime.service import on_signals
from services.runtime.usage import service_parser

ENVIRONMENT = (
    ("AUTOCHEM_ROUTER_LISTEN", "where it listens (default tcp/127.0.0.1:7447; compose: tcp/0.0.0.0:7447)"),
    ("AUTOCHEM_LOG_LEVEL", "DEBUG, INFO (default), WARNING or ERROR"),
)
EXIT_CODES = (
    (0, "clean stop (SIGINT or SIGTERM)"),
    (2, "bad usage or bad configuration: the message names the argument or the variable"),
    (3, "cannot listen on AUTOCHEM_ROUTER_LISTEN (the port is taken)"),
)


def main(argv: Sequence[str] | None = None) -> int:
    service_parser("python -m services.router", "a Zenoh router as a Python process", ENVIRONMENT,
                   exit_codes=EXIT_CODES, bus=False).parse_args(argv)
    listen = os.environ.get("AUTOCHEM_ROUTER_LISTEN", "tcp/127.0.0.1:7447")
    try:
        cfg = BusConfig(service="router", endpoint=listen, mode="router",
                        log_level=os.environ.get("AUTOCHEM_LOG_LEVEL", "INFO").upper())
    except ConfigError as exc:
        setup_logging("router").error("bad configuration: %s", exc)
        return 2
    log = setup_logging("router", cfg.log_level)
    stop = threading.Event()
    on_signals(stop.set)
    try:
        session = zenoh.open(zenoh_config(cfg))
    except zenoh.ZError as exc:
        log.error("cannot listen on %s: %s", listen, str(exc).split(" at ")[0])
        return 3
    with session:
        log.info("router listening on %s (zid %s)", listen, session.zid())
        stop.wait()
        log.info("stopping")
    return 0


if __name__ == "__main__":
    sys.exit(main())
