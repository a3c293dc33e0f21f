"""The action pattern on the bus: an rpc that replies ``accepted`` at once, then a done event.

The goal id is the caller's request id, so ``ActionClient`` registers its waiter before it sends
the request and can never miss a fast ``done``. With an ``AliveWatch`` it also stops waiting, with
``unavailable``, as soon as the service running the goal drops its liveliness token (it died, hung
for a lease, or lost the router), and an abort event (``abort.abortable``) ends the wait at once.
``ActionRunner`` runs one goal at a time on its own thread (one arm, one goal) and always publishes
exactly one done event per accepted goal.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from schemas.base import Error, Message
from schemas.keys import Route
from services.runtime.abort import POLL_S, current_abort
from services.runtime.bus import Bus, RpcError, ServiceError, new_request_id
from services.runtime.log import current_request_id, request_context
from services.runtime.watch import AliveWatch

log = logging.getLogger("autochem.action")

DoneFactory = Callable[[str, str, Error | None, Any], Message]


class ActionRunner:
    """Runs goals one at a time and publishes their done events.

    ``make_done(goal_id, name, error, result)`` builds the done message (``name`` as given to
    ``start``); ``result`` is what the goal's
    function returned (None on error).
    """

    def __init__(self, bus: Bus, done: Route, make_done: DoneFactory) -> None:
        self._bus = bus
        self._done = bus.publisher(done)
        self._make_done = make_done
        self._lock = threading.Lock()
        self.running: str | None = None

    def start(self, fn: Callable[[], Any], *, name: str) -> str:
        """Accept a goal: run ``fn`` on a thread. Raises ServiceError when a goal is running."""
        goal_id = current_request_id()
        if goal_id in ("", "-"):
            goal_id = new_request_id()
        with self._lock:
            if self.running is not None:
                raise ServiceError(Error(code="invalid_request",
                                         message=f"{name}: busy with goal {self.running}; stop it or wait"))
            self.running = goal_id
        threading.Thread(target=self._run, args=(goal_id, fn, name), name=f"goal:{name}", daemon=True).start()
        return goal_id

    def _run(self, goal_id: str, fn: Callable[[], Any], name: str) -> None:
        with request_context(goal_id):
            error: Error | None = None
            result: Any = None
            try:
                result = fn()
            except ServiceError as exc:
                error = exc.error
            except Exception as exc:  # a bug: the goal still ends with a done event
                log.exception("goal %s (%s) failed", goal_id, name)
                error = Error(code="internal", message=f"{name}: {type(exc).__name__}: {exc}")
            finally:
                with self._lock:
                    self.running = None
            self._done.put(self._make_done(goal_id, name, error, result), request_id=goal_id)


class ActionClient:
    """Calls action rpcs and waits for their done events (on ``done``, matched by goal id)."""

    def __init__(self, bus: Bus, done: Route, watch: AliveWatch | None = None) -> None:
        self._bus = bus
        self._lock = threading.Lock()
        self._waiting: dict[str, tuple[threading.Event, list[Any], str]] = {}
        bus.subscribe(done, self._on_done)
        if watch is not None:
            watch.on_lost(self._on_lost)  # the waiter is registered before the goal is sent: no loss is missed

    def _on_done(self, msg: Any) -> None:
        with self._lock:
            entry = self._waiting.get(getattr(msg, "goal_id", ""))
        if entry is not None:
            entry[1].append(msg)
            entry[0].set()

    def _on_lost(self, service: str) -> None:
        with self._lock:
            entries = [e for e in self._waiting.values() if e[2] == service]
        for ev, _, _ in entries:
            ev.set()  # an empty box: the server went away

    def run(self, route: Route, request: Message, *, timeout_s: float) -> Any:
        """Start the goal and return its done message. Raises RpcError: refused at the start
        (the service's Error), ``unavailable`` when the service went away before its done came,
        ``cancelled`` when this thread's abort event was set, or ``timeout`` when no done came in
        ``timeout_s``."""
        goal_id = new_request_id()
        ev: threading.Event = threading.Event()
        box: list[Any] = []
        with self._lock:
            self._waiting[goal_id] = (ev, box, route.service)
        abort = current_abort()
        try:
            self._bus.call(route, request, request_id=goal_id, timeout_s=min(timeout_s, 10.0))
            deadline = time.monotonic() + timeout_s
            while not ev.wait(POLL_S if abort is not None else max(deadline - time.monotonic(), 0.0)):
                if abort is not None and abort.is_set():
                    raise RpcError(Error(code="cancelled", request_id=goal_id,
                                         message=f"{route.rel}: goal {goal_id} abandoned"))
                if time.monotonic() >= deadline:
                    raise RpcError(Error(code="timeout", request_id=goal_id,
                                         message=f"{route.rel}: goal {goal_id} did not finish within {timeout_s:g} s"))
            if not box:
                raise RpcError(Error(code="unavailable", service=route.service, request_id=goal_id,
                                     message=f"{route.rel}: the {route.service} service went away while it ran "
                                     f"goal {goal_id} (its liveliness token was dropped)"))
            return box[0]
        finally:
            with self._lock:
                self._waiting.pop(goal_id, None)
