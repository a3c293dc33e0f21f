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

from schemas.base import EchoReply, EchoRequest, Error, Health, Heartbeat, Message, Ping, Pong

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
)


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
)

BASE_ROUTES: tuple[Route, ...] = _COMMON + (HEARTBEAT, HEARTBEAT_ECHO, HEARTBEAT_CMD, HEARTBEAT_SAID)
