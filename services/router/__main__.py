"""Run a Zenoh router: ``python -m services.router``.

Environment:
    AUTOCHEM_ROUTER_LISTEN    the endpoint to listen on (default ``tls/127.0.0.1:7447`` with
                              certificates, ``tcp/127.0.0.1:7447`` without; compose listens on the
                              container's network)
    AUTOCHEM_CERTS_DIR        the certificates folder (``python -m services.certs``): every link is
                              mutual TLS and the access control of ``services.router.acl`` applies
    AUTOCHEM_IDENTITY         the router's certificate (default ``router``)
    AUTOCHEM_ROUTER_CONNECT   other routers to link to, comma-separated endpoints (default none)
    AUTOCHEM_BUS_INSECURE     ``1`` runs an open router (no TLS, no access control), for tests
                              on loopback; without it and without certificates the router refuses to start
    AUTOCHEM_BUS_ROOT         the key root the access control is written for (default ``lab``)
    AUTOCHEM_BUS_LEASE_MS     the link lease, ms (default 1000)
Multicast scouting and shared memory are off. Stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import threading
from collections.abc import Mapping, Sequence

import zenoh

from services.router.acl import acl_config
from services.runtime.config import BusConfig, ConfigError, lease_from_env, tls_from_env, zenoh_config
from services.runtime.log import setup_logging
from services.runtime.service import on_signals
from services.runtime.usage import service_parser

ENVIRONMENT = (
    ("AUTOCHEM_ROUTER_LISTEN", "where it listens (default tls/127.0.0.1:7447 with certificates, tcp/... without)"),
    ("AUTOCHEM_CERTS_DIR", "the certificates folder (python -m services.certs): mutual TLS and access control"),
    ("AUTOCHEM_IDENTITY", "the router's certificate (default router)"),
    ("AUTOCHEM_ROUTER_CONNECT", "other routers to link to, comma-separated tls/ endpoints (default none)"),
    ("AUTOCHEM_BUS_INSECURE", "1: an open router with no TLS and no access control, for tests on loopback"),
    ("AUTOCHEM_BUS_ROOT", "the key root the access control is written for (default lab)"),
    ("AUTOCHEM_LOG_LEVEL", "DEBUG, INFO (default), WARNING or ERROR"),
    ("AUTOCHEM_BUS_LEASE_MS", "the link lease, ms (default 1000): a hung process is dropped within it"),
)
EXIT_CODES = (
    (0, "clean stop (SIGINT or SIGTERM)"),
    (2, "bad usage or bad configuration: the message names the argument or the variable"),
    (3, "cannot listen on AUTOCHEM_ROUTER_LISTEN (the port is taken)"),
)


def router_config(env: Mapping[str, str]) -> tuple[BusConfig, list[str]]:
    """The router's bus config and the routers it links to. Raises ConfigError naming the variable."""
    tls = tls_from_env("router", env)
    if tls is None and env.get("AUTOCHEM_BUS_INSECURE", "") != "1":
        raise ConfigError("no AUTOCHEM_CERTS_DIR: set it to the certificates folder (python -m services.certs "
                          "creates one), or AUTOCHEM_BUS_INSECURE=1 for an open bus with no TLS nor access control")
    listen = env.get("AUTOCHEM_ROUTER_LISTEN", f"{'tls' if tls else 'tcp'}/127.0.0.1:7447")
    connect = [e.strip() for e in env.get("AUTOCHEM_ROUTER_CONNECT", "").split(",") if e.strip()]
    if tls is not None:
        bad = [e for e in connect if not e.startswith("tls/")]
        if bad:
            raise ConfigError(f"AUTOCHEM_ROUTER_CONNECT: {bad[0]!r} is not a tls/ endpoint (every link is mutual TLS)")
    cfg = BusConfig(service="router", endpoint=listen, mode="router", root=env.get("AUTOCHEM_BUS_ROOT", "lab").strip("/"),
                    tls=tls, log_level=env.get("AUTOCHEM_LOG_LEVEL", "INFO").upper(), lease_ms=lease_from_env(env))
    return cfg, connect


def secure_router_config(cfg: BusConfig, connect: list[str]) -> zenoh.Config:
    """The Zenoh config of the router: ``zenoh_config`` plus its links to other routers and, with
    certificates, the access control generated from the key table."""
    c = zenoh_config(cfg)
    c.insert_json5("connect/endpoints", json.dumps(connect))
    if cfg.tls is not None:
        c.insert_json5("access_control", json.dumps(acl_config(cfg.root)))
    return c


def main(argv: Sequence[str] | None = None) -> int:
    service_parser("python -m services.router", "a Zenoh router as a Python process", ENVIRONMENT,
                   exit_codes=EXIT_CODES, bus=False).parse_args(argv)
    try:
        cfg, connect = router_config(os.environ)
    except ConfigError as exc:
        setup_logging("router").error("bad configuration: %s", exc)
        return 2
    log = setup_logging("router", cfg.log_level)
    stop = threading.Event()
    on_signals(stop.set)
    try:
        session = zenoh.open(secure_router_config(cfg, connect))
    except zenoh.ZError as exc:
        log.error("cannot listen on %s: %s", cfg.endpoint, str(exc).split(" at ")[0])
        return 3
    with session:
        _say_how(log, cfg, connect, str(session.zid()))
        stop.wait()
        log.info("stopping")
    return 0


def _say_how(log: logging.Logger, cfg: BusConfig, connect: list[str], zid: str) -> None:
    if cfg.tls is None:
        log.warning("router listening on %s (zid %s) with NO TLS and NO access control (AUTOCHEM_BUS_INSECURE=1)",
                    cfg.endpoint, zid)
    else:
        log.info("router listening on %s (zid %s): mutual TLS as %r, access control on (root %s)",
                 cfg.endpoint, zid, cfg.tls.name, cfg.root)
    if connect:
        log.info("linking to router(s) %s", ", ".join(connect))


if __name__ == "__main__":
    sys.exit(main())
