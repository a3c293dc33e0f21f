"""play over a real loopback router: verbatim bytes in order, the schedule (on a clock that moves
only when the player waits), offset, filters, prefix/remap, the live-root guard and loop; the
original timing on the wall clock is a ``timing`` test."""

from __future__ import annotations

import io
import json
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from bench.replay import KEYS, make_recording, timing
from recorder import play as play_module
from recorder.play import PlayOptions
from services.runtime.config import BusConfig
from tests.recorder.conftest import Proc, bus_env, cli, client

Arrival = tuple[int, str, bytes, str, bytes | None]
"""(monotonic receipt ns, key, payload, encoding, attachment)"""


class Receiver:
    """Collects the arrivals on ``pattern``."""

    def __init__(self, session: zenoh.Session, pattern: str) -> None:
        self.got: list[Arrival] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(pattern, self._cb)

    def _cb(self, s: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with self.lock:
            self.got.append((t, str(s.key_expr), s.payload.to_bytes(), str(s.encoding), att))

    def wait_count(self, n: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while len(self.got) < n and time.monotonic() < deadline:
            time.sleep(0.01)


def _play(endpoint: str, path: Path, *args: str, timeout_s: float = 30.0) -> Proc:
    proc = Proc(["-m", "recorder", "play", str(path), *args], bus_env(endpoint))
    assert proc.wait(timeout_s) == 0, proc.stderr()
    return proc


def _replay(router: str, tmp_path: Path, rate: float) -> tuple[list[tuple[int, str, bytes]], list[Arrival], Proc]:
    """Play a seeded recording under ``replay/`` at ``rate``: (what was recorded, what arrived, the player)."""
    rec = make_recording(tmp_path / "t.mcap")
    with client(router) as s:
        rx = Receiver(s, "replay/**")
        proc = _play(router, tmp_path / "t.mcap", "--prefix", "replay", "--rate", str(rate))
        rx.wait_count(len(rec), 5.0)
        got = list(rx.got)
    return rec, got, proc


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_play_sends_every_message_verbatim_and_in_order(router: str, tmp_path: Path, rate: float) -> None:
    rec, got, proc = _replay(router, tmp_path, rate)
    assert f"played {len(rec)} messages" in proc.stderr()
    assert len(got) == len(rec)
    # verbatim: same payloads, encodings and attachments, in order, under the prefix
    assert [g[1] for g in got] == [f"replay/{k}" for _, k, _ in rec]
    assert [g[2] for g in got] == [p for _, _, p in rec]
    raw = [g for g in got if g[1].endswith("raw")]
    assert {g[3] for g in raw} == {"image/raw;rgb8"}
    assert [json.loads(g[4] or b"") for g in raw] == [{"i": i} for i in range(1, len(rec), 2)]
    assert all(g[4] is None for g in got if g[1].endswith("beat"))


class FakeTime:
    """Stands in for the ``time`` module inside ``recorder.play``: its clock moves only when the
    player waits, by exactly what it asked for."""

    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        return self.now

    def monotonic(self) -> float:
        return self.now

    def sleep(self, dt_s: float) -> None:
        self.now += max(dt_s, 0.0)


class FakeStop:
    """A stop event that is never set; its waits move the fake clock."""

    def __init__(self, clock: FakeTime) -> None:
        self.clock = clock

    def is_set(self) -> bool:
        return False

    def wait(self, timeout: float | None = None) -> bool:
        self.clock.sleep(timeout or 0.0)
        return False


@pytest.mark.parametrize("rate", [1.0, 2.0, 4.0])
def test_play_schedules_each_message_at_its_recorded_offset_over_the_rate(
        router: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, rate: float) -> None:
    """The player's schedule, on a clock that moves only when it waits: message i goes out at
    (log_time_i - log_time_0) / rate after the first, from the start (no drift), and never early."""
    rec = make_recording(tmp_path / "t.mcap")
    clock = FakeTime()
    sent: list[tuple[float, str, bytes]] = []

    class Recording:
        def __init__(self, pub: Any, key: str) -> None:
            self.pub, self.key = pub, key

        def put(self, payload: bytes, **kw: Any) -> None:
            sent.append((clock.now, self.key, payload))
            self.pub.put(payload, **kw)

        def undeclare(self) -> None:
            self.pub.undeclare()

    declare = play_module._declare
    monkeypatch.setattr(play_module, "time", clock)
    monkeypatch.setattr(play_module, "_declare", lambda session, key: Recording(declare(session, key), key))
    err = io.StringIO()
    stats = play_module.play(PlayOptions(path=str(tmp_path / "t.mcap"), rate=rate, prefix="replay"),
                             BusConfig(service="recorder", endpoint=router), FakeStop(clock), err)  # type: ignore[arg-type]
    assert stats.published == len(rec) and stats.loops == 1
    assert [(k, p) for _, k, p in sent] == [(f"replay/{k}", p) for _, k, p in rec]
    offsets = [t - sent[0][0] for t, _, _ in sent]
    assert offsets == pytest.approx([(t - rec[0][0]) / 1e9 / rate for t, _, _ in rec], abs=1e-9)
    assert stats.max_late_ms == pytest.approx(0.0, abs=1e-6) and stats.late_over_1ms == 0


@pytest.mark.timing
@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_play_reproduces_inter_message_timing(router: str, tmp_path: Path, rate: float) -> None:
    """Arrival gaps on the wall clock: this machine's scheduling is in them, so a busy one can break
    the bounds (bench/replay.py measures the same figures over seeds)."""
    rec, got, proc = _replay(router, tmp_path, rate)
    assert len(got) == len(rec)
    t = timing([t for t, _, _ in rec], [t for t, *_ in got], rate)
    print(f"rate {rate}: {t}; {proc.stderr().strip().splitlines()[-1]}")
    # paced, not dumped: an unpaced player misses each 5-40 ms gap by about its length. The tail
    # (p95, max) is this machine's scheduling, not the player's: bench/replay.py measures it.
    assert t["gap_err_median_ms"] <= 2.0
    # no drift: each message is scheduled from the start; sleeping from the last message instead would
    # add each sleep's overshoot (about 0.1 ms here) and drift by about 8 ms over these 79 gaps
    assert t["drift_ms"] <= 3.0


def test_play_start_offset_filters_and_remap(router: str, tmp_path: Path) -> None:
    rec = make_recording(tmp_path / "t.mcap", n=40)
    offset_s = 0.3
    expected = [(t, k, p) for t, k, p in rec
                if t - rec[0][0] >= offset_s * 1e9 and k == "lab/heartbeat/state/beat"]
    with client(router) as s:
        rx = Receiver(s, "sim2/**")
        proc = _play(router, tmp_path / "t.mcap", "--remap", "lab=sim2", "--start-offset", str(offset_s),
                     "--exclude", "lab/test/**", "--rate", "4")
        rx.wait_count(len(expected), 3.0)
        got = list(rx.got)
    assert 0 < len(expected) < 20
    assert f"played {len(expected)} messages" in proc.stderr()  # and nothing more is on its way
    assert [g[1] for g in got] == ["sim2/heartbeat/state/beat"] * len(expected)
    assert [g[2] for g in got] == [p for _, _, p in expected]


def test_play_refuses_the_live_root_without_allow_live(router: str, tmp_path: Path) -> None:
    rec = make_recording(tmp_path / "t.mcap", n=10)
    with client(router) as s:
        rx = Receiver(s, "**")
        r = cli("play", str(tmp_path / "t.mcap"), endpoint=router)
        assert r.returncode == 2
        assert "refusing to replay" in r.stderr and "--prefix" in r.stderr and "Traceback" not in r.stderr
        r = cli("play", str(tmp_path / "t.mcap"), "--remap", "lab/test=lab/other", endpoint=router)
        assert r.returncode == 2 and "live root" in r.stderr  # a remap that stays under lab/ is refused too
        assert rx.got == []  # nothing was published before refusing
        r = cli("play", str(tmp_path / "t.mcap"), "--allow-live", "--rate", "10", endpoint=router)
        assert r.returncode == 0, r.stderr
        assert "played 10 messages" in r.stderr
        rx.wait_count(10, 3.0)
        # anything the refused runs had sent would have arrived before this run's messages
        assert [g[2] for g in rx.got] == [p for _, _, p in rec]
        assert sorted({g[1] for g in rx.got}) == sorted(KEYS)


def test_play_loop_repeats_until_stopped(router: str, tmp_path: Path) -> None:
    rec = make_recording(tmp_path / "t.mcap", n=10)
    with client(router) as s:
        rx = Receiver(s, "replay/**")
        proc = Proc(["-m", "recorder", "play", str(tmp_path / "t.mcap"), "--prefix", "replay", "--loop",
                     "--rate", "20"], bus_env(router))
        try:
            rx.wait_count(25, 10.0)
            proc.p.send_signal(signal.SIGINT)
            assert proc.wait(10) == 0, proc.stderr()
        finally:
            proc.stop()
        got = list(rx.got)
    payloads = [p for _, _, p in rec]
    assert len(got) >= 25
    assert [g[2] for g in got] == (payloads * (len(got) // 10 + 1))[: len(got)]
    assert "passes" in proc.stderr()
