"""Size and rate limits of the bus: what a route takes and sends, and how often one caller may call it.

The defaults live in the key table (``Route.max_request_bytes``, ``max_reply_bytes``, ``rate``;
``schemas.keys.DEFAULT_MAX_*`` where a route sets none). The environment overrides them:

    AUTOCHEM_MAX_REQUEST_BYTES   the default request/command limit, bytes (routes that set none)
    AUTOCHEM_MAX_REPLY_BYTES     the default reply limit, bytes (routes that set none)
    AUTOCHEM_ROUTE_LIMITS        per-route overrides, comma-separated ``<route>:<what>=<value>``:
                                 ``llm/rpc/validate:request=65536``, ``planner/rpc/plan:reply=1048576``,
                                 ``skills/rpc/execute:rate=2/4`` (per second / burst), ``...:rate=off``
    AUTOCHEM_RATE_LIMITS         ``on`` (default) or ``off``: every rate limit at once

A caller is the Zenoh session id its query or sample declares as its source (``SourceInfo``; the
bus runtime always sets it, and nothing authenticates it); a sender that declares none shares one
bucket per route with every other such sender.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from schemas.base import Error
from schemas.keys import DEFAULT_MAX_REPLY_BYTES, DEFAULT_MAX_REQUEST_BYTES, RateLimit, Route
from services.runtime.config import ConfigError

ANONYMOUS = "anonymous"
MAX_CALLERS_PER_ROUTE = 1024  # beyond this many distinct source ids, new ones share one bucket
OVERFLOW = "overflow"
DROP_LOG_INTERVAL_S = 5.0


@dataclass(frozen=True)
class RouteLimits:
    """A per-route override; None keeps the table's value. ``rate_off`` switches the route's rate off."""

    max_request_bytes: int | None = None
    max_reply_bytes: int | None = None
    rate: RateLimit | None = None
    rate_off: bool = False


@dataclass(frozen=True)
class BusLimits:
    """The limits a bus applies (module docstring). Parse once with ``from_env``."""

    max_request_bytes: int = DEFAULT_MAX_REQUEST_BYTES
    max_reply_bytes: int = DEFAULT_MAX_REPLY_BYTES
    routes: Mapping[str, RouteLimits] = field(default_factory=dict)
    rates: bool = True

    def request_limit(self, route: Route) -> int:
        """The largest request (or command/event payload) ``route`` takes, bytes."""
        o = self.routes.get(route.rel)
        if o is not None and o.max_request_bytes is not None:
            return o.max_request_bytes
        return route.max_request_bytes if route.max_request_bytes is not None else self.max_request_bytes

    def reply_limit(self, route: Route) -> int:
        """The largest reply ``route`` sends, bytes."""
        o = self.routes.get(route.rel)
        if o is not None and o.max_reply_bytes is not None:
            return o.max_reply_bytes
        return route.max_reply_bytes if route.max_reply_bytes is not None else self.max_reply_bytes

    def rate(self, route: Route) -> RateLimit | None:
        """The per-caller rate of ``route``, or None when it has none (or rates are off)."""
        if not self.rates:
            return None
        o = self.routes.get(route.rel)
        if o is not None and o.rate_off:
            return None
        if o is not None and o.rate is not None:
            return o.rate
        return route.rate

    @classmethod
    def from_env(cls, env: Mapping[str, str], table: Mapping[str, Route] | None = None) -> BusLimits:
        """Parse the variables of the module docstring. Raises ConfigError naming the variable."""
        if table is None:
            from schemas.table import TABLE

            table = TABLE
        rates = env.get("AUTOCHEM_RATE_LIMITS", "on").strip().lower()
        if rates not in ("on", "off"):
            raise ConfigError(f"AUTOCHEM_RATE_LIMITS must be on or off, not {rates!r}")
        return cls(
            max_request_bytes=_size(env, "AUTOCHEM_MAX_REQUEST_BYTES", DEFAULT_MAX_REQUEST_BYTES),
            max_reply_bytes=_size(env, "AUTOCHEM_MAX_REPLY_BYTES", DEFAULT_MAX_REPLY_BYTES),
            routes=_route_overrides(env.get("AUTOCHEM_ROUTE_LIMITS", ""), table),
            rates=rates == "on",
        )


def _size(env: Mapping[str, str], name: str, default: int) -> int:
    text = env.get(name)
    if text is None or not text.strip():
        return default
    try:
        n = int(text)
    except ValueError:
        raise ConfigError(f"{name}={text!r} is not a whole number of bytes") from None
    if n < 1:
        raise ConfigError(f"{name} must be >= 1 byte, got {n}")
    return n


def _route_overrides(text: str, table: Mapping[str, Route]) -> dict[str, RouteLimits]:
    what = "AUTOCHEM_ROUTE_LIMITS"
    out: dict[str, RouteLimits] = {}
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        rel, sep, setting = item.rpartition(":")
        name, eq, value = setting.partition("=")
        if not sep or not eq:
            raise ConfigError(f"{what}: {item!r} is not <route>:<request|reply|rate>=<value>")
        if rel not in table:
            raise ConfigError(f"{what}: {rel!r} is not a key of the table (python -m schemas lists them)")
        cur = out.get(rel, RouteLimits())
        try:
            if name == "request":
                cur = RouteLimits(int(value), cur.max_reply_bytes, cur.rate, cur.rate_off)
            elif name == "reply":
                cur = RouteLimits(cur.max_request_bytes, int(value), cur.rate, cur.rate_off)
            elif name == "rate" and value == "off":
                cur = RouteLimits(cur.max_request_bytes, cur.max_reply_bytes, None, True)
            elif name == "rate":
                per_s, slash, burst = value.partition("/")
                if not slash:
                    raise ValueError(f"rate {value!r} is not <per second>/<burst> or off")
                cur = RouteLimits(cur.max_request_bytes, cur.max_reply_bytes, RateLimit(float(per_s), int(burst)))
            else:
                raise ValueError(f"{name!r} is not request, reply or rate")
        except ValueError as exc:
            raise ConfigError(f"{what}: {item!r}: {exc}") from None
        for n in (cur.max_request_bytes, cur.max_reply_bytes):
            if n is not None and n < 1:
                raise ConfigError(f"{what}: {item!r}: a size must be >= 1 byte")
        out[rel] = cur
    return out


class RateLimiter:
    """Token buckets, one per (route, caller); ``clock`` is injectable so tests need not sleep."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._buckets: dict[str, dict[str, tuple[float, float]]] = {}  # rel -> caller -> (tokens, at)

    def take(self, rel: str, caller: str, rate: RateLimit) -> float:
        """Take one token. Returns 0.0 when allowed, else the seconds until a token is there."""
        now = self._clock()
        with self._lock:
            per_route = self._buckets.setdefault(rel, {})
            who = caller or ANONYMOUS
            if who not in per_route and len(per_route) >= MAX_CALLERS_PER_ROUTE:
                who = OVERFLOW
            tokens, at = per_route.get(who, (float(rate.burst), now))
            tokens = min(float(rate.burst), tokens + (now - at) * rate.per_s)
            if tokens >= 1.0:
                per_route[who] = (tokens - 1.0, now)
                return 0.0
            per_route[who] = (tokens, now)
            return (1.0 - tokens) / rate.per_s


class DropLog:
    """Counts payloads dropped per route and logs the count at most once per ``interval_s``."""

    def __init__(self, log: logging.Logger, clock: Callable[[], float] = time.monotonic,
                 interval_s: float = DROP_LOG_INTERVAL_S) -> None:
        self._log = log
        self._clock = clock
        self._interval_s = interval_s
        self._lock = threading.Lock()
        self._pending: dict[tuple[str, str], int] = {}
        self._last: dict[tuple[str, str], float] = {}
        self.total: dict[tuple[str, str], int] = {}

    def drop(self, rel: str, why: str) -> bool:
        """Count one drop of a payload on ``rel`` for reason ``why`` (``rate_limited``, ``too_large``).
        Returns whether this drop was logged (the first in its interval)."""
        k = (rel, why)
        now = self._clock()
        with self._lock:
            self.total[k] = self.total.get(k, 0) + 1
            self._pending[k] = self._pending.get(k, 0) + 1
            last = self._last.get(k)
            if last is not None and now - last < self._interval_s:
                return False
            n, self._pending[k], self._last[k] = self._pending[k], 0, now
        self._log.warning("dropped %d payload(s) on %s (%s; %d in all)", n, rel, why, self.total[k])
        return True


class Guard:
    """The checks a bus makes before and after a handler, as typed Errors (None: go on)."""

    def __init__(self, limits: BusLimits, log: logging.Logger, clock: Callable[[], float] = time.monotonic) -> None:
        self.limits = limits
        self.rates = RateLimiter(clock)
        self.drops = DropLog(log, clock)

    def request(self, route: Route, size: int, caller: str) -> Error | None:
        """``too_large`` when an rpc request of ``size`` bytes is over its route's limit, ``rate_limited``
        when ``caller`` is over its route's rate (a token is taken only when the size is fine)."""
        limit = self.limits.request_limit(route)
        if size > limit:
            return Error(code="too_large", field="payload",
                         message=f"{route.rel}: the request is {size} bytes; this route takes at most {limit}")
        rate = self.limits.rate(route)
        wait_s = self.rates.take(route.rel, caller, rate) if rate is not None else 0.0
        if rate is not None and wait_s > 0:
            return Error(code="rate_limited", message=f"{route.rel}: caller {caller or ANONYMOUS} is over "
                         f"{rate.per_s:g} calls/s (burst {rate.burst}); retry in {wait_s:.2f} s")
        return None

    def reply(self, route: Route, size: int) -> Error | None:
        """``too_large`` when a reply of ``size`` bytes is over its route's limit."""
        limit = self.limits.reply_limit(route)
        if size > limit:
            return Error(code="too_large",
                         message=f"{route.rel}: the reply is {size} bytes; this route sends at most {limit}")
        return None

    def payload(self, route: Route, key: str, size: int, caller: str) -> tuple[bool, Error | None]:
        """Whether a command/event payload of ``size`` bytes from ``caller`` may be delivered; a dropped
        one is counted, and the Error to report is returned at most once per log interval."""
        limit = self.limits.request_limit(route)
        if size > limit:
            said = self.drops.drop(route.rel, "too_large")
            return False, Error(code="too_large", message=f"{key}: a payload of {size} bytes is over the route's "
                                f"limit of {limit} bytes; dropped") if said else None
        rate = self.limits.rate(route)
        if rate is not None and self.rates.take(route.rel, caller, rate) > 0:
            self.drops.drop(route.rel, "rate_limited")
            return False, None
        return True, None
