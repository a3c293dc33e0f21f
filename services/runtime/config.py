"""Typed bus configuration, parsed once in a service's ``main()`` from its arguments and environment.

Environment (as compose sets it):
    AUTOCHEM_ZENOH_ENDPOINT   router endpoint, e.g. ``tcp/router:7447`` (default ``tcp/127.0.0.1:7447``)
    AUTOCHEM_ZENOH_MODE       ``client`` (default, behind a router) or ``peer``
    AUTOCHEM_BUS_ROOT         key root, default ``lab``
    AUTOCHEM_CONNECT_TIMEOUT_S  how long to retry the router before giving up (default 30)
    AUTOCHEM_LOG_LEVEL        DEBUG, INFO (default), WARNING, ERROR
    AUTOCHEM_CERTS_DIR        the certificates folder (``python -m services.certs``): with it the
                              process joins over mutual TLS as AUTOCHEM_IDENTITY
    AUTOCHEM_IDENTITY         whose certificate to present (default: the service's own name)
    AUTOCHEM_BUS_LEASE_MS     the link lease, ms (default 1000): a process that stops answering is
                              known to be gone, its liveliness token dropped, within one lease
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# where ``python -m services up`` keeps the certificates of the system it runs on this machine
LOCAL_CERTS_DIR = pathlib.Path(__file__).resolve().parents[2] / "certs"
Mode = Literal["client", "peer", "router"]
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
DEFAULT_LEASE_MS = 1000
"""Zenoh's link lease. Its own default is 10 s, so a hung (SIGSTOPped) process held its liveliness
token, and every call waiting on it, for 10 s. With 1 s (keep-alives every 250 ms) the executive
halts a run on a lost service within 2 s of the fault (bench/faults.py)."""
KEEP_ALIVES_PER_LEASE = 4

BUS_ENVIRONMENT: tuple[tuple[str, str], ...] = (
    ("AUTOCHEM_ZENOH_ENDPOINT", f"the router to connect to (default {DEFAULT_ENDPOINT})"),
    ("AUTOCHEM_ZENOH_MODE", "client (default, behind a router) or peer"),
    ("AUTOCHEM_BUS_ROOT", "the root of every key (default lab)"),
    ("AUTOCHEM_CONNECT_TIMEOUT_S", "how long to retry the router at start, s (default 30)"),
    ("AUTOCHEM_CERTS_DIR", "the certificates folder: every link is mutual TLS (the launcher sets it)"),
    ("AUTOCHEM_IDENTITY", "whose certificate to present (default: the service's own name)"),
    ("AUTOCHEM_LOG_LEVEL", "DEBUG, INFO (default), WARNING or ERROR"),
    ("AUTOCHEM_BUS_LEASE_MS", f"the link lease, ms (default {DEFAULT_LEASE_MS}): a hung process is dropped within it"),
)
"""The variables every bus process reads (the module docstring), for its ``--help``."""


class ConfigError(ValueError):
    """A setting is missing or malformed; the message names the variable."""


@dataclass(frozen=True)
class TlsIdentity:
    """Who a process is on the bus: ``<certs_dir>/<name>.pem`` and ``.key``, signed by ``ca.pem``.

    The router's access control knows each process by its certificate's common name, which is
    ``name`` (``python -m services.certs`` writes them so).
    """

    name: str
    certs_dir: pathlib.Path

    @property
    def ca(self) -> pathlib.Path:
        return self.certs_dir / "ca.pem"

    @property
    def cert(self) -> pathlib.Path:
        return self.certs_dir / f"{self.name}.pem"

    @property
    def key(self) -> pathlib.Path:
        return self.certs_dir / f"{self.name}.key"

    def check(self) -> None:
        """Raises ConfigError naming the first file that is missing."""
        for f in (self.ca, self.cert, self.key):
            if not f.is_file():
                raise ConfigError(f"AUTOCHEM_CERTS_DIR={self.certs_dir}: no {f.name} for identity {self.name!r} "
                                  "(python -m services.certs creates them)")

    def link_config(self) -> dict[str, Any]:
        """Zenoh's ``transport/link/tls``: the same certificate to listen and to connect, the peer's
        certificate required and checked against the CA (mutual TLS), the server's name checked."""
        return {
            "root_ca_certificate": str(self.ca),
            "listen_certificate": str(self.cert),
            "listen_private_key": str(self.key),
            "connect_certificate": str(self.cert),
            "connect_private_key": str(self.key),
            "enable_mtls": True,
            "verify_name_on_connect": True,
        }


def local_system_env(env: Mapping[str, str], port: int = 7447) -> dict[str, str]:
    """``env`` with, where it names no endpoint, the system ``python -m services up`` runs here:
    its router on 127.0.0.1:``port`` over TLS, with the certificates in ``LOCAL_CERTS_DIR``.
    For the commands a person types (``ps``, the recorder), never for a service."""
    out = dict(env)
    if "AUTOCHEM_ZENOH_ENDPOINT" not in out:
        out["AUTOCHEM_ZENOH_ENDPOINT"] = f"tls/127.0.0.1:{port}"
        out.setdefault("AUTOCHEM_CERTS_DIR", str(LOCAL_CERTS_DIR))
    return out


def lease_from_env(env: Mapping[str, str]) -> int:
    """AUTOCHEM_BUS_LEASE_MS, or the default. Raises ConfigError naming the variable."""
    raw = env.get("AUTOCHEM_BUS_LEASE_MS", "").strip()
    if not raw:
        return DEFAULT_LEASE_MS
    try:
        return int(raw)
    except ValueError:
        raise ConfigError(f"AUTOCHEM_BUS_LEASE_MS={raw!r} is not a whole number of ms") from None


def tls_from_env(default_identity: str, env: Mapping[str, str]) -> TlsIdentity | None:
    """The identity from AUTOCHEM_CERTS_DIR and AUTOCHEM_IDENTITY; None when no folder is set.
    Raises ConfigError when a file of the identity is missing."""
    certs = env.get("AUTOCHEM_CERTS_DIR", "").strip()
    if not certs:
        return None
    tls = TlsIdentity(env.get("AUTOCHEM_IDENTITY", "").strip() or default_identity, pathlib.Path(certs).resolve())
    tls.check()
    return tls


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    service: the service name (``lab/<service>/...``); endpoint: the router to connect to
    (or, in router mode, to listen on), by default a router on this machine at Zenoh's port 7447;
    mode: client behind a router (the default: every service), peer for in-process tests, router
    for the router itself; root: the key root, ``lab`` as in ``schemas.keys``; connect_timeout_s:
    how long to keep retrying the router at start-up, in s (services may start before the router);
    log_level: the level of the service's log (a ``logging`` level name, INFO by default);
    lease_ms: the link lease (a peer that sends nothing for this long is dropped).
    """

    service: str
    endpoint: str = DEFAULT_ENDPOINT
    mode: Mode = "client"
    root: str = "lab"
    connect_timeout_s: float = 30.0
    log_level: str = "INFO"
    tls: TlsIdentity | None = None
    lease_ms: int = DEFAULT_LEASE_MS

    def __post_init__(self) -> None:
        if self.mode not in ("client", "peer", "router"):
            raise ConfigError(f"AUTOCHEM_ZENOH_MODE must be client, peer or router, not {self.mode!r}")
        if not self.endpoint.startswith(("tcp/", "udp/", "tls/", "quic/", "unixsock-stream/")):
            raise ConfigError(f"AUTOCHEM_ZENOH_ENDPOINT {self.endpoint!r} is not a Zenoh endpoint like tcp/host:7447")
        if not self.root or "/" in self.root.strip("/") and "*" in self.root:
            raise ConfigError(f"AUTOCHEM_BUS_ROOT {self.root!r} is not a plain key prefix")
        if self.connect_timeout_s <= 0:
            raise ConfigError("AUTOCHEM_CONNECT_TIMEOUT_S must be > 0")
        if self.tls is not None and not self.endpoint.startswith("tls/"):
            raise ConfigError(f"AUTOCHEM_CERTS_DIR is set, so AUTOCHEM_ZENOH_ENDPOINT must be tls/host:port, "
                              f"not {self.endpoint!r}")
        if not 100 <= self.lease_ms <= 60_000:
            raise ConfigError(f"AUTOCHEM_BUS_LEASE_MS must be 100..60000 ms, not {self.lease_ms}")
        if self.log_level not in LOG_LEVELS:
            raise ConfigError(f"AUTOCHEM_LOG_LEVEL must be {', '.join(LOG_LEVELS[:-1])} or {LOG_LEVELS[-1]}, "
                              f"not {self.log_level!r}")

    @classmethod
    def from_env(cls, service: str, env: Mapping[str, str], identity: str | None = None) -> BusConfig:
        """Build from environment variables (see the module docstring). ``identity``: whose
        certificate to present when AUTOCHEM_IDENTITY is unset (default: ``service``). Raises ConfigError."""
        try:
            timeout = float(env.get("AUTOCHEM_CONNECT_TIMEOUT_S", "30"))
        except ValueError:
            raise ConfigError(
                f"AUTOCHEM_CONNECT_TIMEOUT_S={env['AUTOCHEM_CONNECT_TIMEOUT_S']!r} is not a number"
            ) from None
        mode = env.get("AUTOCHEM_ZENOH_MODE", "client")
        lease = lease_from_env(env)
        return cls(
            service=service,
            endpoint=env.get("AUTOCHEM_ZENOH_ENDPOINT", DEFAULT_ENDPOINT),
            mode=mode,  # type: ignore[arg-type]  # checked in __post_init__
            root=env.get("AUTOCHEM_BUS_ROOT", "lab").strip("/"),
            connect_timeout_s=timeout,
            log_level=env.get("AUTOCHEM_LOG_LEVEL", "INFO").upper(),
            tls=tls_from_env(identity or service, env),
            lease_ms=lease,
        )

    def with_service(self, service: str) -> BusConfig:
        return replace(self, service=service)


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The Zenoh config for ``cfg``: multicast scouting and shared memory off, explicit endpoints.

    A client connects to ``cfg.endpoint``; a router listens on it; a peer (in-process tests)
    neither listens nor connects, so nothing leaves the process. With ``cfg.tls`` every link is
    mutual TLS with that identity's certificate.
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
    c.insert_json5("transport/link/tx/lease", str(cfg.lease_ms))
    c.insert_json5("transport/link/tx/keep_alive", str(KEEP_ALIVES_PER_LEASE))
    if cfg.tls is not None:
        c.insert_json5("transport/link/tls", json.dumps(cfg.tls.link_config()))
    return c
