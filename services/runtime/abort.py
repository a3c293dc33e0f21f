"""Calls that a fault or a cancel cuts short.

``abortable(event)`` marks the calls a thread makes while inside it: ``Bus.call`` and
``ActionClient.run`` end with a ``cancelled`` RpcError within ``POLL_S`` of ``event`` being set,
instead of waiting out their time-out (a plan may take 120 s).

    with abortable(run_cancelled):
        bus.call(planner.PLAN, req, timeout_s=120)   # RpcError(cancelled) once run_cancelled is set
"""

from __future__ import annotations

import contextvars
import threading
from collections.abc import Iterator
from contextlib import contextmanager

POLL_S = 0.05
"""How often a wait looks at its abort event (the event has no way to wake a Zenoh channel)."""

_ABORT: contextvars.ContextVar[threading.Event | None] = contextvars.ContextVar("autochem_abort", default=None)


@contextmanager
def abortable(event: threading.Event) -> Iterator[None]:
    """Within the block, this thread's bus calls and action waits end once ``event`` is set."""
    token = _ABORT.set(event)
    try:
        yield
    finally:
        _ABORT.reset(token)


@contextmanager
def unabortable() -> Iterator[None]:
    """Within the block, this thread's calls run to their end whatever its abort event says (the stop
    that a cancel sends must go out)."""
    token = _ABORT.set(None)
    try:
        yield
    finally:
        _ABORT.reset(token)


def current_abort() -> threading.Event | None:
    """The abort event of this thread's calls, if it is in an ``abortable`` block."""
    return _ABORT.get()
