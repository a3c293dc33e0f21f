"""kill -9 during recording, then recover: every message older than 1 s before the kill is kept.

The messages are small (about 60 kB/s in all), so the 256 KiB chunk never fills during the test:
what survives the kill is what the 0.5 s timer flush wrote out.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import zenoh

from tests.recorder.conftest import cli, client, start_recorder, wait_matching

RATE_HZ = 200


def test_kill_9_then_recover_keeps_everything_older_than_one_second(router: str, tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    rec = start_recorder(router, out)  # default --flush-s 0.5
    sent_ns: list[int] = []
    kill_ns = 0
    try:
        with client(router) as s:
            block = zenoh.CongestionControl.BLOCK
            beat = s.declare_publisher("lab/test/telemetry", congestion_control=block)
            frame = s.declare_publisher("lab/test/frame", congestion_control=block)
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
                beat.put(json.dumps({"seq": i}).encode(), encoding="application/json")
                frame.put(bytes([i % 256]) * 200, encoding="image/raw;gray8",
                          attachment=json.dumps({"seq": i}).encode())
                i += 1
                time.sleep(max(t0 + i / RATE_HZ - time.monotonic(), 0.0))
        assert rec.wait(5) == -signal.SIGKILL
    finally:
        rec.stop()

    r = cli("info", str(out))
    assert r.returncode == 1 and "truncated" in r.stdout and "python -m recorder recover" in r.stdout
    assert "Traceback" not in r.stderr

    fixed = tmp_path / "fixed.mcap"
    r = cli("recover", str(out), str(fixed))
    assert r.returncode == 0, r.stderr
    assert "was cut; saved" in r.stderr

    r = cli("cat", str(fixed), "--include", "lab/test/telemetry")
    assert r.returncode == 0, r.stderr
    got = [json.loads(line)["value"]["seq"] for line in r.stdout.splitlines()]
    r = cli("cat", str(fixed), "--include", "lab/test/frame")
    frames = [json.loads(line)["attachment"]["seq"] for line in r.stdout.splitlines()]
    old = [seq for seq, t in enumerate(sent_ns) if t < kill_ns - 1_000_000_000]
    before_kill = sum(1 for t in sent_ns if t < kill_ns)
    print(f"sent before the kill: {before_kill}, older than 1 s: {len(old)}, recovered: {len(got)} telemetry, "
          f"{len(frames)} frames; lost: {before_kill - len(got)} (~{(before_kill - len(got)) / RATE_HZ:.2f} s)")
    assert len(old) > 300
    assert before_kill - len(got) <= RATE_HZ  # at most about one second lost
    assert got[: len(old)] == old  # all of them, in order
    assert got == list(range(len(got)))  # and nothing out of order or duplicated after them
    assert frames[: len(old)] == old
    info = json.loads(cli("info", str(fixed), "--json").stdout)
    assert info["complete"] is True and info["messages"] == len(got) + len(frames)
