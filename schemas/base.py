"""Base types shared by every message: the Message base class, Header, Pose, Error, Health.

Rules for every message type (see schemas/README.md for schema evolution):
- a frozen, keyword-only msgspec Struct that forbids unknown fields;
- a class-level ``VERSION``; the wire encoding is ``application/json;<Name>@<VERSION>``;
- SI units, with the unit in the field name where a bare number is ambiguous.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import msgspec


class Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Base of every message on the bus. Subclasses bump ``VERSION`` on a breaking change."""

    VERSION: ClassVar[int] = 1

    @classmethod
    def schema_name(cls) -> str:
        """The name used as the Zenoh encoding schema and the MCAP schema name: ``Name@1``."""
        return f"{cls.__name__}@{cls.VERSION}"


class Header(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Stamp and correlation id carried by messages that need them.

    stamp_ns: sim time in ns (the sim owns the clock); 0 when the sender has no sim time yet.
    request_id: the id of the request this message belongs to; "" for unsolicited telemetry.
    """

    stamp_ns: int = 0
    request_id: str = ""


class Pose(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A rigid transform T_parent_child: position in m, orientation as a unit quaternion (w, x, y, z).

    The frames are named by the field that holds the Pose (``T_base_tag``) or by ``frame``.
    """

    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    frame: str = "base"


ErrorCode = Literal[
    "decode",  # the payload is not valid JSON
    "validation",  # JSON, but not the message type the key expects
    "unknown_method",  # an rpc key that the service does not serve
    "unknown_object",  # an id that is not in the inventory
    "invalid_request",  # well-formed, but the request cannot be taken as given
    "too_large",  # a field longer than the service's configured limit (refused before any work on it)
    "not_allowed",  # a choice (a backend, say) that the service's configuration does not allow
    "infeasible",  # physically impossible
    "planning_failed",
    "execution_failed",
    "timeout",
    "unavailable",  # a service that should answer did not
    "cancelled",
    "too_large",  # a request or reply over its route's size limit; the message names both sizes
    "rate_limited",  # a caller sent more than its route's rate allows; the message says when to retry
    "internal",  # a bug: the message says where
]


class Error(Message, frozen=True, kw_only=True):
    """A typed failure. ``message`` names the field, object or step that is wrong."""

    code: ErrorCode
    message: str
    field: str | None = None
    object_id: str | None = None
    step: int | None = None
    service: str = ""
    request_id: str = ""


HealthStatus = Literal["starting", "ok", "degraded", "stopping"]


class Health(Message, frozen=True, kw_only=True):
    """Periodic self-report of a service on ``lab/<svc>/state/health``."""

    header: Header = Header()
    service: str
    status: HealthStatus
    pid: int
    uptime_s: float
    detail: str = ""


class Heartbeat(Message, frozen=True, kw_only=True):
    """A counter published by the heartbeat service, used by the demo and the bus tests."""

    header: Header = Header()
    seq: int
    wall_time_ns: int


class Accepted(Message, frozen=True, kw_only=True):
    """Reply of every action rpc (the skills', the sim's trajectory and dispense): the goal runs;
    watch that service's done event for ``goal_id``. ``skill`` names the action."""

    goal_id: str
    skill: str


class Ping(Message, frozen=True, kw_only=True):
    """Request of every service's built-in ``rpc/ping``: echoes ``payload`` back."""

    payload: str = ""


class Pong(Message, frozen=True, kw_only=True):
    """Reply of ``rpc/ping``."""

    service: str
    payload: str
    uptime_s: float


AUDIT_TEXT_MAX = 65536
"""The most characters of a request or reply an audit record copies (the digest covers the rest)."""


class RpcAudit(Message, frozen=True, kw_only=True):
    """An audit copy of one rpc, published by the serving bus on ``lab/<svc>/event/audit``.

    route: the rpc's key relative to the root (``sim/rpc/trajectory``); caller: the Zenoh session
    id the caller declared as its source (self-declared, not authenticated), "" when it declared
    none; request and reply (or error) as the UTF-8 text of their bytes, cut at ``AUDIT_TEXT_MAX``
    characters (``*_bytes`` and ``*_sha256`` are of the whole payload); outcome: ``ok``, or the
    Error's code; duration_s: handler time, s.
    """

    header: Header = Header()
    route: str
    caller: str = ""
    request_id: str = ""
    request: str
    request_bytes: int
    request_sha256: str
    reply: str = ""
    reply_bytes: int = 0
    reply_sha256: str = ""
    outcome: str
    duration_s: float = 0.0
    truncated: bool = False


class EchoRequest(Message, frozen=True, kw_only=True):
    """Request of ``heartbeat/rpc/echo``: a typed round trip used by the demo and the bus tests."""

    text: str
    repeat: int = 1


class EchoReply(Message, frozen=True, kw_only=True):
    """Reply of ``heartbeat/rpc/echo``: ``text`` repeated ``repeat`` times."""

    text: str
    seq: int
