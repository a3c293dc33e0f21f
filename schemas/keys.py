"""The one table that pairs each Zenoh key expression with its message type.

Keys are written relative to the bus root (``lab`` by default):
``<svc>/state/<name>`` periodic telemetry, ``<svc>/event/<name>`` progress/done/error events,
``<svc>/rpc/<method>`` request/reply (queryables), ``<svc>/cmd/<name>`` fire-and-forget commands,
and the liveliness token ``<svc>/alive``. Services import these ``Route`` constants and never
write a key string of their own.
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass
from typing import Literal

from schemas.base import EchoReply, EchoRequest, Error, Health, Heartbeat, Message, Ping, Pong, RpcAudit

RouteKind = Literal["state", "event", "rpc", "cmd"]

SERVICES: tuple[str, ...] = (
    "router",
    "recorder",
    "heartbeat",
    "sim",
    "perception",
    "planner",
    "llm",
    "skills",
    "executive",
    "viz",
    "viewer",
    "launcher",
)


DEFAULT_MAX_REQUEST_BYTES = 1 << 20
"""The largest request (rpc) or command/event payload a route takes, by default: 1 MiB."""
DEFAULT_MAX_REPLY_BYTES = 8 << 20
"""The largest rpc reply a route sends, by default: 8 MiB (a long trajectory or run report fits)."""


@dataclass(frozen=True)
class RateLimit:
    """A token bucket per caller: ``per_s`` tokens a second, at most ``burst`` saved up."""

    per_s: float
    burst: int

    def __post_init__(self) -> None:
        if not (self.per_s > 0 and self.burst >= 1):
            raise ValueError(f"a rate limit needs per_s > 0 and burst >= 1, got {self.per_s}/{self.burst}")


# Rates for the routes that move hardware. Streams (the pour's velocity commands) run at the
# control rate, which at a high real-time factor is hundreds a second of wall time; single moves
# are a few a second at most even when the sim runs as fast as it can.
STREAM_RATE = RateLimit(per_s=1000.0, burst=2000)
MOVE_RATE = RateLimit(per_s=20.0, burst=40)
SKILL_RATE = RateLimit(per_s=5.0, burst=10)
RUN_RATE = RateLimit(per_s=1.0, burst=5)


@dataclass(frozen=True)
class Route:
    """One row of the table. ``reply`` is set for rpc routes only."""

    service: str
    kind: RouteKind
    name: str
    type: builtins.type[Message]
    reply: builtins.type[Message] | None = None
    doc: str = ""
    # lossy routes (camera frames, high-rate telemetry that is superseded at once) use Zenoh's
    # DROP congestion control; everything else blocks rather than lose a message.
    lossy: bool = False
    # binary routes carry raw bytes as the payload and the typed message as the attachment.
    binary: bool = False
    # size limits in bytes (None: DEFAULT_MAX_REQUEST_BYTES / DEFAULT_MAX_REPLY_BYTES); the bus
    # config can override both (services.runtime.limits)
    max_request_bytes: int | None = None
    max_reply_bytes: int | None = None
    # routes that move hardware have a per-caller rate; None: not rate limited
    rate: RateLimit | None = None

    def __post_init__(self) -> None:
        if self.service not in SERVICES:
            raise ValueError(f"unknown service {self.service!r}; known: {', '.join(SERVICES)}")
        if (self.kind == "rpc") != (self.reply is not None):
            raise ValueError(f"route {self.rel}: rpc routes need a reply type, others must not have one")
        if self.binary and self.kind == "rpc":
            raise ValueError(f"route {self.rel}: rpc routes carry JSON, not binary payloads")

    @property
    def rel(self) -> str:
        """The key relative to the root, e.g. ``sim/state/clock``."""
        return f"{self.service}/{self.kind}/{self.name}"

    def key(self, root: str = "lab") -> str:
        """The full key expression under ``root``."""
        return f"{root}/{self.rel}"


def alive_key(service: str, root: str = "lab") -> str:
    """The liveliness token key of a service."""
    return f"{root}/{service}/alive"


def health_route(service: str) -> Route:
    return Route(service, "state", "health", Health, doc="periodic self-report")


def error_route(service: str) -> Route:
    return Route(service, "event", "error", Error, doc="payloads this service could not take, and other failures")


def audit_route(service: str) -> Route:
    return Route(service, "event", "audit", RpcAudit, doc="a copy of every rpc request and its reply (audit trail)")


def ping_route(service: str) -> Route:
    return Route(service, "rpc", "ping", Ping, Pong, doc="built-in liveness round trip")


HEARTBEAT = Route("heartbeat", "state", "beat", Heartbeat, doc="1 Hz counter (demo, tests)")
HEARTBEAT_ECHO = Route("heartbeat", "rpc", "echo", EchoRequest, EchoReply, doc="typed echo (demo, tests)")
HEARTBEAT_CMD = Route("heartbeat", "cmd", "say", EchoRequest, doc="fire-and-forget: say the text (tests)")
HEARTBEAT_SAID = Route("heartbeat", "event", "said", EchoReply, doc="what cmd/say was told, once per command")

_SERVING = tuple(s for s in SERVICES if s != "router")
_COMMON: tuple[Route, ...] = (
    tuple(health_route(s) for s in _SERVING)
    + tuple(error_route(s) for s in _SERVING)
    + tuple(ping_route(s) for s in _SERVING)
    + tuple(audit_route(s) for s in _SERVING)
)

BASE_ROUTES: tuple[Route, ...] = _COMMON + (HEARTBEAT, HEARTBEAT_ECHO, HEARTBEAT_CMD, HEARTBEAT_SAID)
