"""Waits on conditions, for tests that would otherwise sleep until the bus or a process settles.

Each wait polls with a deadline and fails naming what it waited for. Two facts of Zenoh let a
test wait for the bus itself instead of sleeping:

- A publisher knows whether a subscriber matches it (``wait_matching``, ``wait_subscribed``):
  that is the direction this session -> a remote subscriber.
- Declarations travel in order, from this session through the router to each other session. So
  once a message from service S reaches a subscription declared after all the others of this
  session, S had already learnt of every earlier one, and what S publishes from then on reaches
  them (``wait_heard``): that is the direction remote publisher -> this session's subscribers.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import zenoh

from schemas.keys import Route
from services.runtime.bus import Bus

T = TypeVar("T")


def wait_until(cond: Callable[[], T], timeout_s: float = 10.0, what: str = "the condition",
               poll_s: float = 0.01) -> T:
    """Poll ``cond()`` until it returns something truthy, and return that. Raises AssertionError
    naming ``what`` when ``timeout_s`` passes first."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = cond()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(poll_s)


def is_matching(pub: zenoh.Publisher) -> bool:
    status: Any = pub.matching_status  # a MatchingStatus at run time; the 1.10 stubs say bool
    return bool(status.matching)


def wait_matching(pubs: Sequence[zenoh.Publisher], timeout_s: float = 10.0) -> None:
    """Block until every publisher has a matching subscriber. Raises AssertionError after ``timeout_s``."""
    wait_until(lambda: all(is_matching(p) for p in pubs), timeout_s, "a matching subscriber", poll_s=0.002)


def wait_subscribed(session: zenoh.Session, key: str, timeout_s: float = 10.0) -> None:
    """Block until ``session`` knows a subscriber on ``key``, so that its puts there are delivered
    (matching is per session: any publisher of this session on ``key`` then matches too)."""
    pub = session.declare_publisher(key)
    try:
        wait_until(lambda: is_matching(pub), timeout_s, f"a subscriber on {key}", poll_s=0.002)
    finally:
        pub.undeclare()


def wait_heard(bus: Bus, route: Route, timeout_s: float = 15.0) -> None:
    """Block until a message on ``route`` (a periodic stream of the service that owns it) reaches a
    subscription declared now, after every earlier one of ``bus``'s session: from then on that
    service routes to all of them (module docstring). Raises AssertionError after ``timeout_s``."""
    heard = threading.Event()
    sub = bus.session.declare_subscriber(bus.key(route), lambda _s: heard.set())
    try:
        if not heard.wait(timeout_s):
            raise AssertionError(f"nothing arrived on {bus.key(route)} within {timeout_s:g} s")
    finally:
        sub.undeclare()
