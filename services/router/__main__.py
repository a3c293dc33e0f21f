"""Run a Zenoh router: ``python -m services.router``.

Environment: AUTOCHEM_ROUTER_LISTEN (default ``tcp/127.0.0.1:7447``; compose uses
``tcp/0.0.0.0:7447``). Multicast scouting and shared memory are off. Stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import os
import sys
import threading

import zenoh

from services.runtime.config import BusConfig, ConfigError, zenoh_config
from services.runtime.log import setup_logging
from services.runtime.service import on_signals


def main() -> int:
    log = setup_logging("router", os.environ.get("AUTOCHEM_LOG_LEVEL", "INFO").upper())
    listen = os.environ.get("AUTOCHEM_ROUTER_LISTEN", "tcp/127.0.0.1:7447")
    try:
        cfg = BusConfig(service="router", endpoint=listen, mode="router")
    except ConfigError as exc:
        log.error("bad configuration: %s", exc)
        return 2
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
