"""Local process helpers: a router on a free loopback port, a service subprocess, a clean stop.

Used by the tests and the benchmarks to build a real multi-process bus on one machine.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from services.runtime.bus import Bus


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_port(port: int, timeout_s: float = 10.0) -> None:
    """Block until something accepts on 127.0.0.1:port. Raises TimeoutError."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")


@dataclass
class Router:
    """A router process and how to reach it."""

    port: int
    proc: subprocess.Popen[bytes]

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def env(self, **extra: str) -> dict[str, str]:
        """This process's environment, pointed at the router."""
        env = dict(os.environ)
        env.update(AUTOCHEM_ZENOH_ENDPOINT=self.endpoint, AUTOCHEM_CONNECT_TIMEOUT_S="10", PYTHONUNBUFFERED="1")
        env.update(extra)
        return env


def start_router(port: int | None = None) -> Router:
    """Start ``python -m services.router`` on ``port`` (a free one by default) and wait until it listens."""
    port = port or free_port()
    # an open router: the tests that use it are on loopback and test the services, not the access control
    env = dict(os.environ, AUTOCHEM_ROUTER_LISTEN=f"tcp/127.0.0.1:{port}", AUTOCHEM_BUS_INSECURE="1")
    proc = subprocess.Popen([sys.executable, "-m", "services.router"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_port(port)
    except TimeoutError:
        stop_process(proc)
        raise
    return Router(port, proc)


def spawn_service(module: str, router: Router, *args: str, env: Mapping[str, str] | None = None
                  ) -> subprocess.Popen[bytes]:
    """Start ``python -m module args`` against ``router``, stdout and stderr captured together."""
    return subprocess.Popen([sys.executable, "-m", module, *args], env=router.env(**dict(env or {})),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int:
    """SIGTERM, then SIGKILL after ``timeout_s``; returns the exit code (-9 when it had to be killed)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return -9
    return proc.returncode


def wait_alive(bus: Bus, name: str, proc: subprocess.Popen[bytes] | None = None, timeout_s: float = 60.0) -> None:
    """Block until service ``name`` declares its liveliness token. Raises RuntimeError when ``proc``
    (the service's process, if given) exits first, with its output, or when ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while name not in bus.alive_services(timeout_s=0.5):
        if proc is not None and proc.poll() is not None:
            out = proc.stdout.read().decode("utf-8", "replace") if proc.stdout else ""
            raise RuntimeError(f"{name} exited with code {proc.returncode} before it was alive:\n{out}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"{name} never declared its liveliness token within {timeout_s:g} s")
        time.sleep(0.1)
