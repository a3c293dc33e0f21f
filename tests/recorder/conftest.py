"""Loopback fixtures for the recorder tests: a real router process, a client session, CLI runners.

Every process started here is bounded by a timeout and stopped by the fixture that started it.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
import zenoh

from services.runtime.local import start_router, stop_process

REPO = Path(__file__).resolve().parents[2]


def bus_env(endpoint: str, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")}
    env.update({"AUTOCHEM_ZENOH_ENDPOINT": endpoint, "AUTOCHEM_CONNECT_TIMEOUT_S": "10", "PYTHONUNBUFFERED": "1"})
    env.update(extra)
    return env


class Proc:
    """A subprocess whose stderr lines are collected by a thread, so a test can wait for one."""

    def __init__(self, args: Sequence[str], env: dict[str, str]) -> None:
        self.p = subprocess.Popen([sys.executable, *args], cwd=REPO, env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._q: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._t = threading.Thread(target=self._pump, daemon=True)
        self._t.start()

    def _pump(self) -> None:
        assert self.p.stderr is not None
        for line in self.p.stderr:
            self.lines.append(line)
            self._q.put(line)

    def wait_line(self, needle: str, timeout_s: float = 15.0) -> str:
        """The first stderr line that contains ``needle``, waiting up to ``timeout_s`` for it."""
        return self.wait_for(lambda line: needle in line, f"a line with {needle!r}", timeout_s)

    def wait_for(self, pred: Callable[[str], bool], what: str, timeout_s: float = 15.0) -> str:
        """The first stderr line for which ``pred`` holds, waiting up to ``timeout_s`` for it.
        Raises AssertionError naming ``what``, with the stderr so far."""
        deadline = time.monotonic() + timeout_s
        for line in list(self.lines):
            if pred(line):
                return line
        while time.monotonic() < deadline:
            try:
                line = self._q.get(timeout=0.1)
            except queue.Empty:
                if self.p.poll() is not None and self._q.empty():
                    break
                continue
            if pred(line):
                return line
        raise AssertionError(f"no {what} within {timeout_s} s; stderr so far:\n{''.join(self.lines)}")

    def wait(self, timeout_s: float = 20.0) -> int:
        rc = self.p.wait(timeout_s)
        self._t.join(2.0)
        return rc

    def stderr(self) -> str:
        return "".join(self.lines)

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(5)


@pytest.fixture()
def router() -> Iterator[str]:
    """A ``python -m services.router`` process on a free loopback port; yields its endpoint
    (the recorder's tests talk raw Zenoh, so they want the endpoint, not the Router object)."""
    r = start_router()
    try:
        yield r.endpoint
    finally:
        stop_process(r.proc)


@contextmanager
def client(endpoint: str) -> Iterator[zenoh.Session]:
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "false")
    s = zenoh.open(c)
    try:
        yield s
    finally:
        s.close()


def start_recorder(endpoint: str, out: Path, *args: str) -> Proc:
    proc = Proc(["-m", "recorder", "record", "--out", str(out), "--progress-s", "0.5", *args], bus_env(endpoint))
    proc.wait_line("recording ")
    return proc


def cli(*args: str, endpoint: str = "tcp/127.0.0.1:9", timeout_s: float = 60.0,
        extra_env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m recorder ARGS`` to completion."""
    return subprocess.run([sys.executable, "-m", "recorder", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout_s, env=bus_env(endpoint, **(extra_env or {})))


def info_json(path: Path) -> dict[str, Any]:
    r = cli("info", str(path), "--json")
    assert r.returncode == 0, r.stderr
    out: dict[str, Any] = json.loads(r.stdout)
    return out


def counts_by_topic(info: dict[str, Any]) -> dict[str, int]:
    chans = info["channels"]
    out: dict[str, int] = {}
    for c in chans:
        out[c["topic"]] = out.get(c["topic"], 0) + int(c["count"])
    return out
