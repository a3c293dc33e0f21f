"""Shared fixtures: a real Zenoh router on a free loopback port, service subprocesses."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator

import pytest

from services.runtime.local import Router, free_port, spawn_service, start_router, stop_process

os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = ["Router", "free_port", "spawn", "start_router", "stop"]

stop = stop_process


@pytest.fixture
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop(r.proc)


def spawn(module: str, router: Router, *args: str, **env: str) -> subprocess.Popen[bytes]:
    """Start ``python -m module`` against ``router`` with output captured."""
    return spawn_service(module, router, *args, env=env)
