"""Shared fixtures: a real Zenoh router on a free loopback port, service subprocesses, raw queries."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from typing import Any

import pytest

from services.runtime.bus import Bus
from services.runtime.local import Router, free_port, spawn_service, start_router, stop_process

__all__ = ["Router", "free_port", "raw_get", "spawn", "start_router", "stop"]

stop = stop_process


@pytest.fixture
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop(r.proc)


def spawn(module: str, router: Router, *args: str, **env: str) -> subprocess.Popen[bytes]:
    """Start ``python -m module`` against ``router`` with output captured."""
    return spawn_service(module, router, *args, env=env)


def raw_get(bus: Bus, key: str, payload: bytes, timeout_s: float) -> tuple[str, dict[str, Any]]:
    """Query ``key`` with raw bytes (bypassing the typed client) and expect exactly one reply:
    ("ok", its JSON) or ("err", the JSON of its error)."""
    replies = list(bus.session.get(key, payload=payload, timeout=timeout_s))
    assert len(replies) == 1
    r = replies[0]
    if r.ok is not None:
        return "ok", json.loads(r.ok.payload.to_bytes())
    assert r.err is not None
    return "err", json.loads(r.err.payload.to_bytes())
