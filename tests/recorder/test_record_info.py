"""record -> info/cat over a real loopback router: exact counts, verbatim bytes, schemas, clean stops."""

from __future__ import annotations

import json
import re
import signal
from collections.abc import Callable
from pathlib import Path

import msgspec
import zenoh
from mcap.reader import make_reader

from schemas.base import Heartbeat
from schemas.jsonschema import schema_bytes
from tests.recorder.conftest import cli, client, counts_by_topic, info_json, start_recorder
from tests.waits import wait_matching

BEAT = "lab/heartbeat/state/beat"
JSON_KEY = "lab/test/json"
RAW_KEY = "lab/test/raw"
COUNTS = {BEAT: 200, JSON_KEY: 180, RAW_KEY: 120}  # 500 in all


def _beat(i: int) -> bytes:
    return msgspec.json.encode(Heartbeat(seq=i, wall_time_ns=10_000 + i))


def _raw(i: int) -> bytes:
    return bytes((i + j) % 256 for j in range(3000))


def _publish_burst(endpoint: str, recorded: Callable[[], object]) -> None:
    """500 messages on 3 keys, interleaved, as fast as BLOCK congestion control lets them go; the
    session stays open until ``recorded()`` returns (the recorder has them all)."""
    with client(endpoint) as s:
        block = zenoh.CongestionControl.BLOCK
        pubs = {k: s.declare_publisher(k, congestion_control=block) for k in COUNTS}
        wait_matching(list(pubs.values()))
        for i in range(max(COUNTS.values())):
            if i < COUNTS[BEAT]:
                pubs[BEAT].put(_beat(i), encoding="application/json;Heartbeat@1")
            if i < COUNTS[JSON_KEY]:  # what zenoh-cli sends: JSON text, no encoding, plus a request id
                pubs[JSON_KEY].put(json.dumps({"i": i}).encode(), attachment=f"rid{i}".encode())
            if i < COUNTS[RAW_KEY]:  # a binary frame with a JSON header attachment
                pubs[RAW_KEY].put(_raw(i), encoding="image/raw;rgb8",
                                  attachment=json.dumps({"header": {"stamp_ns": 7_000 + i}, "i": i}).encode())
        recorded()


def test_record_then_info_counts_exactly_what_was_published(router: str, tmp_path: Path) -> None:
    out = tmp_path / "burst.mcap"
    rec = start_recorder(router, out)
    try:
        # the progress line counts what the writer has written
        _publish_burst(router, lambda: rec.wait_for(lambda line: "[record]" in line and " 500 msgs" in line,
                                                    "a progress line counting 500 messages", timeout_s=30))
        rec.p.send_signal(signal.SIGINT)
        assert rec.wait() == 0, rec.stderr()
    finally:
        rec.stop()
    assert "recorded 500 messages" in rec.stderr()
    assert "[record]" in rec.stderr()  # the periodic progress line

    info = info_json(out)
    assert info["complete"] is True
    assert info["messages"] == 500
    assert info["attachments"] == COUNTS[JSON_KEY] + COUNTS[RAW_KEY]
    counts = counts_by_topic(info)
    assert counts == {**COUNTS, JSON_KEY + "#attachment": 180, RAW_KEY + "#attachment": 120}
    chans = {c["topic"]: c for c in info["channels"]}
    assert chans[BEAT]["schema"] == "Heartbeat@1"
    assert chans[BEAT]["zenoh_encoding"] == "application/json;Heartbeat@1"
    assert chans[JSON_KEY]["message_encoding"] == "json" and chans[JSON_KEY]["schema"] == ""
    assert chans[RAW_KEY]["message_encoding"] == "image/raw;rgb8" and chans[RAW_KEY]["schema"] == ""
    span = (info["end_ns"] - info["start_ns"]) / 1e9
    assert abs(float(chans[BEAT]["rate_hz"]) - 200 / span) < 1e-3 * max(1.0, 200 / span)

    # the file is a valid MCAP for mcap's own seeking reader, with the jsonschema of the msgspec type
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 800  # 500 payloads + 300 attachments
        schema = next(s for s in summary.schemas.values() if s.name == "Heartbeat@1")
        assert schema.encoding == "jsonschema" and schema.data == schema_bytes(Heartbeat)
        ch = next(c for c in summary.channels.values() if c.topic == BEAT)
        assert ch.metadata["zenoh_key"] == BEAT and ch.metadata["zenoh_encoding"] == "application/json;Heartbeat@1"
        beats = [m.data for _, c, m in reader.iter_messages(topics=[BEAT])]
    assert beats == [_beat(i) for i in range(200)]  # verbatim, in order


def test_cat_prints_ndjson_with_values_attachments_and_filters(router: str, tmp_path: Path) -> None:
    out = tmp_path / "cat.mcap"
    rec = start_recorder(router, out, "--max-messages", "500")
    try:
        codes: list[int] = []
        _publish_burst(router, lambda: codes.append(rec.wait()))
        assert codes == [0], rec.stderr()  # stops by itself at 500
    finally:
        rec.stop()
    r = cli("cat", str(out), "--include", "lab/test/**", "--exclude", RAW_KEY)
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    assert [row["value"] for row in rows] == [{"i": i} for i in range(180)]
    assert {row["key"] for row in rows} == {JSON_KEY}
    assert rows[7]["attachment"] == "rid7" and rows[7]["attachment_format"] == "text"
    assert rows[7]["encoding"] == "zenoh/bytes" and rows[7]["publish_time_ns"] == rows[7]["log_time_ns"]

    r = cli("cat", str(out), "--include", RAW_KEY, "--max", "3")
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    assert len(rows) == 3 and r.returncode == 0
    import base64
    assert base64.b64decode(rows[2]["value"]) == _raw(2) and rows[2]["value_format"] == "base64"
    assert rows[2]["attachment"] == {"header": {"stamp_ns": 7002}, "i": 2}
    assert rows[2]["publish_time_ns"] == 7002  # publish time from the header stamp in the attachment


def _progress_count(line: str) -> int | None:
    """The message count of a ``[record]`` progress line (None for any other line)."""
    m = re.match(r"\[record\]\s+[\d.]+ s\s+([\d,]+) msgs", line)
    return int(m.group(1).replace(",", "")) if m else None


def test_record_a_live_service_stops_by_duration_and_on_sigterm(router: str, tmp_path: Path) -> None:
    from tests.recorder.conftest import Proc, bus_env

    hb = Proc(["-m", "services.heartbeat"], bus_env(router, AUTOCHEM_HEARTBEAT_HZ="50"))
    try:
        hb.wait_line("up:")
        timed = start_recorder(router, tmp_path / "timed.mcap", "--duration", "1.5")
        assert timed.wait(10) == 0, timed.stderr()  # stopped by itself
        term = start_recorder(router, tmp_path / "term.mcap")
        # 60 messages are at least 58 beats, 20 ms apart or more: over 1 s of the heartbeat's clock,
        # so they span one of its 1 Hz health messages too
        seen = term.wait_for(lambda line: (_progress_count(line) or 0) >= 60, "a progress line counting 60 messages",
                             timeout_s=30)
        term.p.send_signal(signal.SIGTERM)
        assert term.wait(10) == 0, term.stderr()
    finally:
        hb.p.terminate()
        hb.wait(10)
    summary = re.search(r"recorded ([\d,]+) messages on \d+ channels in ([\d.]+) s", timed.stderr())
    assert summary is not None, timed.stderr()
    assert float(summary.group(2)) >= 1.5  # --duration does not stop it early
    assert info_json(tmp_path / "timed.mcap")["messages"] == int(summary.group(1).replace(",", ""))
    assert info_json(tmp_path / "term.mcap")["messages"] >= (_progress_count(seen) or 0)  # all it had before the signal
    for name in ("timed.mcap", "term.mcap"):
        info = info_json(tmp_path / name)
        assert info["complete"] is True
        chans = {c["topic"]: c for c in info["channels"]}
        beat = chans[BEAT]
        assert beat["schema"] == "Heartbeat@1"
        assert chans["lab/heartbeat/state/health"]["schema"] == "Health@1"
        r = cli("cat", str(tmp_path / name), "--include", BEAT)
        seqs = [json.loads(line)["value"]["seq"] for line in r.stdout.splitlines()]
        assert len(seqs) == beat["count"] > 0
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no gap: nothing lost in between
