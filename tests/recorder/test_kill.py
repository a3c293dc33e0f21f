"""kill -9 during recording, then recover: the file keeps, in order, every message that reached the
disk before the kill (and, on the wall clock, everything older than 1 s before it: a ``timing`` test).

The messages are small (about 60 kB/s in all), so the 256 KiB chunk never fills during the test:
what survives the kill is what the 0.5 s timer flush wrote out.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import time
from pathlib import Path

import pytest
import zenoh

from tests.recorder.conftest import cli, client, start_recorder
from tests.waits import wait_matching

RATE_HZ = 200


def _publishers(s: zenoh.Session) -> tuple[zenoh.Publisher, zenoh.Publisher]:
    block = zenoh.CongestionControl.BLOCK
    return (s.declare_publisher("lab/test/telemetry", congestion_control=block),
            s.declare_publisher("lab/test/frame", congestion_control=block))


def _send(beat: zenoh.Publisher, frame: zenoh.Publisher, i: int) -> None:
    beat.put(json.dumps({"seq": i}).encode(), encoding="application/json")
    frame.put(bytes([i % 256]) * 200, encoding="image/raw;gray8", attachment=json.dumps({"seq": i}).encode())


def _recovered(path: Path, tmp_path: Path) -> tuple[list[int], list[int]]:
    """The telemetry and frame sequence numbers that ``recover`` saves from ``path``."""
    fixed = tmp_path / f"{path.stem}.fixed.mcap"
    r = cli("recover", str(path), str(fixed))
    assert r.returncode == 0, r.stderr
    assert "was cut; saved" in r.stderr
    r = cli("cat", str(fixed), "--include", "lab/test/telemetry")
    assert r.returncode == 0, r.stderr
    got = [json.loads(line)["value"]["seq"] for line in r.stdout.splitlines()]
    r = cli("cat", str(fixed), "--include", "lab/test/frame")
    assert r.returncode == 0, r.stderr
    frames = [json.loads(line)["attachment"]["seq"] for line in r.stdout.splitlines()]
    info = json.loads(cli("info", str(fixed), "--json").stdout)
    assert info["complete"] is True and info["messages"] == len(got) + len(frames)
    return got, frames


def test_kill_9_then_recover_keeps_what_reached_the_disk_in_order(router: str, tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    snapshot = tmp_path / "snapshot.mcap"
    rec = start_recorder(router, out)  # default --flush-s 0.5
    try:
        with client(router) as s:
            beat, frame = _publishers(s)
            wait_matching([beat, frame])
            sizes = [out.stat().st_size]  # grows once per timer flush, by a whole chunk
            t0 = time.monotonic()
            i = 0
            while len(sizes) < 6:
                assert time.monotonic() - t0 < 60, f"the file grew {len(sizes) - 1} times in 60 s"
                _send(beat, frame, i)
                i += 1
                if (size := out.stat().st_size) > sizes[-1]:
                    sizes.append(size)
                    if len(sizes) == 4:
                        # the third flush has begun, so the second (sent to while this loop ran) is whole
                        shutil.copyfile(out, snapshot)
                time.sleep(max(t0 + i / RATE_HZ - time.monotonic(), 0.0))
            # the fifth flush has begun: the fourth, written after the snapshot, is whole too
            os.kill(rec.p.pid, signal.SIGKILL)
        assert rec.wait(5) == -signal.SIGKILL
    finally:
        rec.stop()

    r = cli("info", str(out))
    assert r.returncode == 1 and "truncated" in r.stdout and "python -m recorder recover" in r.stdout
    assert "Traceback" not in r.stderr

    got, frames = _recovered(out, tmp_path)
    before, before_frames = _recovered(snapshot, tmp_path)
    print(f"sent {i}; on disk at the snapshot {len(before)}, recovered after the kill {len(got)} telemetry, "
          f"{len(frames)} frames")
    assert 0 < len(before) < len(got) <= i  # what was on disk stays, and later flushes added to it
    assert got == list(range(len(got)))  # the first messages sent, in order, none duplicated
    assert frames == list(range(len(frames))) and abs(len(frames) - len(got)) <= 1
    assert got[: len(before)] == before and frames[: len(before_frames)] == before_frames


@pytest.mark.timing
def test_kill_9_then_recover_keeps_everything_older_than_one_second(router: str, tmp_path: Path) -> None:
    """On the wall clock: a recorder that keeps up flushes every 0.5 s, so a kill loses at most about
    the last second (bench/recorder.py measures the loss with ``--kill-after-s``)."""
    out = tmp_path / "killed.mcap"
    rec = start_recorder(router, out)  # default --flush-s 0.5
    sent_ns: list[int] = []
    kill_ns = 0
    try:
        with client(router) as s:
            beat, frame = _publishers(s)
            wait_matching([beat, frame])
            t0 = time.monotonic()
            i = 0
            # the recorder's 0.5 s flush timer started just before t0, so at t0 + 3.4 s the open chunk
            # holds about 0.4 s of data: close to the worst case for the timer flush
            while time.monotonic() - t0 < 3.7:
                if kill_ns == 0 and time.monotonic() - t0 >= 3.4:
                    os.kill(rec.p.pid, signal.SIGKILL)
                    kill_ns = time.time_ns()
                sent_ns.append(time.time_ns())
                _send(beat, frame, i)
                i += 1
                time.sleep(max(t0 + i / RATE_HZ - time.monotonic(), 0.0))
        assert rec.wait(5) == -signal.SIGKILL
    finally:
        rec.stop()

    got, frames = _recovered(out, tmp_path)
    old = [seq for seq, t in enumerate(sent_ns) if t < kill_ns - 1_000_000_000]
    before_kill = sum(1 for t in sent_ns if t < kill_ns)
    print(f"sent before the kill: {before_kill}, older than 1 s: {len(old)}, recovered: {len(got)} telemetry, "
          f"{len(frames)} frames; lost: {before_kill - len(got)} (~{(before_kill - len(got)) / RATE_HZ:.2f} s)")
    assert len(old) > 300
    assert before_kill - len(got) <= RATE_HZ  # at most about one second lost
    assert got[: len(old)] == old  # all of them, in order
    assert got == list(range(len(got)))  # and nothing out of order or duplicated after them
    assert frames[: len(old)] == old
