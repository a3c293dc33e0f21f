"""Shared fixtures: a real Zenoh router on a free loopback port, service subprocesses, a client bus."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_port(port: int, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")


@dataclass
class Router:
    port: int
    proc: subprocess.Popen[bytes]

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def env(self, **extra: str) -> dict[str, str]:
        env = dict(os.environ)
        env.update(AUTOCHEM_ZENOH_ENDPOINT=self.endpoint, AUTOCHEM_CONNECT_TIMEOUT_S="10", PYTHONUNBUFFERED="1")
        env.update(extra)
        return env


def start_router(port: int | None = None) -> Router:
    port = port or free_port()
    env = dict(os.environ, AUTOCHEM_ROUTER_LISTEN=f"tcp/127.0.0.1:{port}")
    proc = subprocess.Popen([sys.executable, "-m", "services.router"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_port(port)
    return Router(port, proc)


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int:
    """SIGTERM, then SIGKILL; returns the exit code. Asserting on it catches hangs at exit."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return -9
    return proc.returncode


@pytest.fixture
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop(r.proc)


def spawn(module: str, router: Router, *args: str, **env: str) -> subprocess.Popen[bytes]:
    """Start ``python -m module`` against ``router`` with output captured."""
    return subprocess.Popen([sys.executable, "-m", module, *args], env=router.env(**env),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
