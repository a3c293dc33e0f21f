"""Typed bus configuration, parsed once in a service's ``main()`` from its arguments and environment.

Environment (as compose sets it):
    AUTOCHEM_ZENOH_ENDPOINT   router endpoint, e.g. ``tcp/router:7447`` (default ``tcp/127.0.0.1:7447``)
    AUTOCHEM_ZENOH_MODE       ``client`` (default, behind a router) or ``peer``
    AUTOCHEM_BUS_ROOT         key root, default ``lab``
    AUTOCHEM_CONNECT_TIMEOUT_S  how long to retry the router before giving up (default 30)
    AUTOCHEM_LOG_LEVEL        DEBUG, INFO (default), WARNING, ERROR
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Literal

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
Mode = Literal["client", "peer", "router"]
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")

BUS_ENVIRONMENT: tuple[tuple[str, str], ...] = (
    ("AUTOCHEM_ZENOH_ENDPOINT", f"the router to connect to (default {DEFAULT_ENDPOINT})"),
    ("AUTOCHEM_ZENOH_MODE", "client (default, behind a router) or peer"),
    ("AUTOCHEM_BUS_ROOT", "the root of every key (default lab)"),
    ("AUTOCHEM_CONNECT_TIMEOUT_S", "how long to retry the router at start, s (default 30)"),
    ("AUTOCHEM_LOG_LEVEL", "DEBUG, INFO (default), WARNING or ERROR"),
)
"""The variables every bus process reads (the module docstring), for its ``--help``."""


class ConfigError(ValueError):
    """A setting is missing or malformed; the message names the variable."""


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    service: the service name (``lab/<service>/...``); endpoint: the router to connect to
    (or, in router mode, to listen on), by default a router on this machine at Zenoh's port 7447;
    mode: client behind a router (the default: every service), peer for in-process tests, router
    for the router itself; root: the key root, ``lab`` as in ``schemas.keys``; connect_timeout_s:
    how long to keep retrying the router at start-up, in s (services may start before the router);
    log_level: the level of the service's log (a ``logging`` level name, INFO by default).
    """

    service: str
    endpoint: str = DEFAULT_ENDPOINT
    mode: Mode = "client"
    root: str = "lab"
    connect_timeout_s: float = 30.0
    log_level: str = "INFO"

    def __post_init__(self) -> None:
        if self.mode not in ("client", "peer", "router"):
            raise ConfigError(f"AUTOCHEM_ZENOH_MODE must be client, peer or router, not {self.mode!r}")
        if not self.endpoint.startswith(("tcp/", "udp/", "tls/", "quic/", "unixsock-stream/")):
            raise ConfigError(f"AUTOCHEM_ZENOH_ENDPOINT {self.endpoint!r} is not a Zenoh endpoint like tcp/host:7447")
        if not self.root or "/" in self.root.strip("/") and "*" in self.root:
            raise ConfigError(f"AUTOCHEM_BUS_ROOT {self.root!r} is not a plain key prefix")
        if self.connect_timeout_s <= 0:
            raise ConfigError("AUTOCHEM_CONNECT_TIMEOUT_S must be > 0")
        if self.log_level not in LOG_LEVELS:
            raise ConfigError(f"AUTOCHEM_LOG_LEVEL must be {', '.join(LOG_LEVELS[:-1])} or {LOG_LEVELS[-1]}, "
                              f"not {self.log_level!r}")

    @classmethod
    def from_env(cls, service: str, env: Mapping[str, str]) -> BusConfig:
        """Build from environment variables (see the module docstring). Raises ConfigError."""
        try:
            timeout = float(env.get("AUTOCHEM_CONNECT_TIMEOUT_S", "30"))
        except ValueError:
            raise ConfigError(
                f"AUTOCHEM_CONNECT_TIMEOUT_S={env['AUTOCHEM_CONNECT_TIMEOUT_S']!r} is not a number"
            ) from None
        mode = env.get("AUTOCHEM_ZENOH_MODE", "client")
        return cls(
            service=service,
            endpoint=env.get("AUTOCHEM_ZENOH_ENDPOINT", DEFAULT_ENDPOINT),
            mode=mode,  # type: ignore[arg-type]  # checked in __post_init__
            root=env.get("AUTOCHEM_BUS_ROOT", "lab").strip("/"),
            connect_timeout_s=timeout,
            log_level=env.get("AUTOCHEM_LOG_LEVEL", "INFO").upper(),
        )

    def with_service(self, service: str) -> BusConfig:
        return replace(self, service=service)


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The Zenoh config for ``cfg``: multicast scouting and shared memory off, explicit endpoints.

    A client connects to ``cfg.endpoint``; a router listens on it; a peer (in-process tests)
    neither listens nor connects, so nothing leaves the process.
    """
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(cfg.mode))
    listen: list[str] = [cfg.endpoint] if cfg.mode == "router" else []
    connect: list[str] = [cfg.endpoint] if cfg.mode == "client" else []
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", json.dumps(cfg.mode != "peer"))
    c.insert_json5("transport/shared_memory/enabled", "false")
    return c
