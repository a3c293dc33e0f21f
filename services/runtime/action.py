"""The action pattern on the bus: an rpc that replies ``accepted`` at once, then a done event.

The goal id is the caller's request id, so ``ActionClient`` registers its waiter before it sends
the request and can never miss a fast ``done``. ``ActionRunner`` runs one goal at a time on its
own thread (one arm, one goal) and always publishes exactly one done event per accepted goal.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from schemas.base import Error, Message
from schemas.keys import Route
from services.runtime.bus import Bus, RpcError, ServiceError, new_request_id
from services.runtime.log import current_request_id, request_context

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

    def __init__(self, bus: Bus, done: Route) -> None:
        self._bus = bus
        self._lock = threading.Lock()
        self._waiting: dict[str, tuple[threading.Event, list[Any]]] = {}
        bus.subscribe(done, self._on_done)

    def _on_done(self, msg: Any) -> None:
        with self._lock:
            entry = self._waiting.get(getattr(msg, "goal_id", ""))
        if entry is not None:
            entry[1].append(msg)
            entry[0].set()

    def run(self, route: Route, request: Message, *, timeout_s: float) -> Any:
        """Start the goal and return its done message. Raises RpcError: refused at the start
        (the service's Error), or ``timeout`` when no done came in ``timeout_s``."""
        goal_id = new_request_id()
        ev: threading.Event = threading.Event()
        box: list[Any] = []
        with self._lock:
            self._waiting[goal_id] = (ev, box)
        try:
            self._bus.call(route, request, request_id=goal_id, timeout_s=min(timeout_s, 10.0))
            if not ev.wait(timeout_s):
                raise RpcError(Error(code="timeout", request_id=goal_id,
                                     message=f"{route.rel}: goal {goal_id} did not finish within {timeout_s:g} s"))
            return box[0]
        finally:
            with self._lock:
                self._waiting.pop(goal_id, None)
