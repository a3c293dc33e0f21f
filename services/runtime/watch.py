"""Who is on the bus now, and what to do when one goes: liveliness tokens, watched.

Every service declares ``<root>/<svc>/alive``. Zenoh drops a token when its session closes, its
process dies (the link closes) or it stops answering for one link lease (``AUTOCHEM_BUS_LEASE_MS``,
1 s by default: a hung process). ``AliveWatch`` keeps the set of services whose token is present and
calls its listeners when one goes, so that a process waiting on another learns of its loss at once
rather than at the end of a long time-out.

    watch = AliveWatch(bus)
    watch.on_lost(lambda name: print(name, "went away"))
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import zenoh

if TYPE_CHECKING:
    from services.runtime.bus import Bus

log = logging.getLogger("autochem.watch")

Listener = Callable[[str], None]


class AliveWatch:
    """The services whose liveliness token is present, kept from a liveliness subscriber (with
    history, so the set is complete from the start). Listeners run on Zenoh's thread: they must be
    quick (set an event, start a thread)."""

    def __init__(self, bus: Bus) -> None:
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._lost: list[Listener] = []
        self._back: list[Listener] = []
        self._changed = threading.Condition(self._lock)
        bus.watch_liveliness(self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        name = str(sample.key_expr).split("/")[-2]
        gone = sample.kind == zenoh.SampleKind.DELETE
        with self._lock:
            (self._alive.discard if gone else self._alive.add)(name)
            listeners = list(self._lost if gone else self._back)
            self._changed.notify_all()
        for fn in listeners:
            try:
                fn(name)
            except Exception:  # a listener's bug must not stop the watch
                log.exception("liveliness listener failed for %s", name)

    def alive(self, name: str) -> bool:
        with self._lock:
            return name in self._alive

    def names(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._alive)

    def wait_alive(self, name: str, timeout_s: float) -> bool:
        """Block until ``name``'s token is present; False after ``timeout_s``."""
        with self._lock:
            return self._changed.wait_for(lambda: name in self._alive, timeout_s)

    def on_lost(self, fn: Listener) -> None:
        """Call ``fn(service)`` whenever a service's token goes away."""
        with self._lock:
            self._lost.append(fn)

    def on_back(self, fn: Listener) -> None:
        """Call ``fn(service)`` whenever a service's token appears (again)."""
        with self._lock:
            self._back.append(fn)
