"""The recording as an audit trail: rpc requests and replies are recorded with the caller, and a payload
that does not decode into its type is recorded on a flagged channel, never under the type's schema."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import msgspec
import pytest

from recorder.errors import RecorderError
from recorder.mcapio import McapSink, Scan
from schemas.base import EchoRequest, Heartbeat, RpcAudit
from schemas.keys import HEARTBEAT_ECHO, audit_route
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig
from services.runtime.local import wait_alive
from tests.recorder.conftest import Proc, bus_env, cli, start_recorder
from tests.waits import wait_matching, wait_until

BEAT = "lab/heartbeat/state/beat"
FORGED = b'{"seq": "not a number", "wall_time_ns": 1}'


def test_a_payload_that_does_not_decode_goes_to_the_invalid_channel(tmp_path: Path) -> None:
    out = tmp_path / "forged.mcap"
    sink = McapSink(str(out), root="lab")
    good = msgspec.json.encode(Heartbeat(seq=1, wall_time_ns=2))
    enc = "application/json;Heartbeat@1"
    sink.write(BEAT, enc, good, None, 1_000)
    sink.write(BEAT, enc, FORGED, b"rid-7", 2_000)
    sink.write(BEAT, "application/json;Pong@1", b'{"service":"x","payload":"","uptime_s":1}', None, 3_000)
    sink.write("lab/test/free", "application/json", b'{"anything": 1}', None, 4_000)  # no type: schemaless
    sink.close()
    scan = Scan(str(out))
    got = list(scan.samples())
    assert [(r.key, r.kind, r.schema) for r in got] == [
        (BEAT, "put", "Heartbeat@1"), (BEAT, "invalid", "Heartbeat@1"), (BEAT, "invalid", "Heartbeat@1"),
        ("lab/test/free", "put", "")]
    forged = got[1]
    assert forged.payload == FORGED and forged.attachment == b"rid-7"
    assert "Expected `int`, got `str` - at `$.seq`" in forged.error
    assert "the encoding names Pong@1; heartbeat/state/beat carries Heartbeat@1" in got[2].error
    by_topic = {ch.topic: ch for ch in scan.channels.values()}
    flagged = by_topic["invalid/" + BEAT]
    assert flagged.schema_id == 0 and flagged.metadata["zenoh_part"] == "invalid"
    assert flagged.metadata["expected_schema"] == "Heartbeat@1"
    typed = by_topic[BEAT]
    assert scan.schemas[typed.schema_id].name == "Heartbeat@1"
    info = json.loads(cli("info", str(out), "--json").stdout)
    assert info["messages"] == 4 and info["attachments"] == 2  # the error note counts with the attachments
    lines = [json.loads(x) for x in cli("cat", str(out)).stdout.splitlines()]
    assert lines[1]["kind"] == "invalid" and "$.seq" in lines[1]["error"]


def test_rpc_calls_are_recorded_with_caller_request_and_reply(router: str, tmp_path: Path) -> None:
    out = tmp_path / "audit.mcap"
    hb = Proc(["-m", "services.heartbeat"], bus_env(router))
    rec = start_recorder(router, out)
    try:
        with Bus.open(BusConfig(service="executive", endpoint=router)) as bus:
            wait_alive(bus, "heartbeat", timeout_s=20)
            audits: list[RpcAudit] = []
            bus.subscribe(audit_route("heartbeat"), audits.append)
            wait_until(lambda: _call(bus, audits), timeout_s=15, what="an audited echo")
            with_rid = bus.call(HEARTBEAT_ECHO, EchoRequest(text="move the arm", repeat=2), request_id="rid-audit")
            assert with_rid.text == "move the armmove the arm"
            with pytest.raises(RpcError, match="too_large"):
                bus.call(HEARTBEAT_ECHO, EchoRequest(text="x" * 70_000))
            pub = bus.session.declare_publisher(BEAT)
            wait_matching([pub])
            pub.put(FORGED, encoding="application/json;Heartbeat@1")
            pub.undeclare()
            zid = str(bus.session.zid())
            rec.wait_for(lambda line: "[record]" in line and _flushed(out), "two audit records and the forged beat",
                         timeout_s=30)
    finally:
        rec.p.send_signal(signal.SIGINT)
        assert rec.wait() == 0, rec.stderr()
        hb.p.send_signal(signal.SIGTERM)
        hb.wait()
    samples = list(Scan(str(out)).samples())
    audit = [msgspec.json.decode(r.payload, type=RpcAudit) for r in samples
             if r.key == "lab/heartbeat/event/audit" and r.kind == "put"]
    assert {r.schema for r in samples if r.key == "lab/heartbeat/event/audit"} == {"RpcAudit@1"}
    moved = next(a for a in audit if a.request_id == "rid-audit")
    assert moved.caller == zid and moved.route == "heartbeat/rpc/echo" and moved.outcome == "ok"
    assert json.loads(moved.request) == {"text": "move the arm", "repeat": 2}
    assert json.loads(moved.reply)["text"] == "move the armmove the arm"
    big = next(a for a in audit if a.outcome == "too_large")
    assert big.request_bytes > 70_000 and big.truncated and len(big.request) == 65536 and big.caller == zid
    invalid = [r for r in samples if r.kind == "invalid"]
    assert len(invalid) == 1 and invalid[0].key == BEAT and invalid[0].payload == FORGED
    assert not [r for r in samples if r.key == BEAT and r.kind == "put" and r.payload == FORGED]


def _call(bus: Bus, audits: list[RpcAudit]) -> bool:
    """One echo, then whether its audit record arrived (the subscription reaches the service)."""
    bus.call(HEARTBEAT_ECHO, EchoRequest(text="warm-up"), timeout_s=2)
    return any(json.loads(a.request)["text"] == "warm-up" for a in audits)


def _flushed(out: Path) -> bool:
    """Whether the recording in progress (its flushed chunks) holds the two audit records past the
    warm-up and the forged beat; not yet while the recorder has not written the file's header."""
    try:
        got = list(Scan(str(out)).samples())
    except RecorderError:  # the file is created before its magic bytes are written
        return False
    audits = [r for r in got if r.key == "lab/heartbeat/event/audit" and b"warm-up" not in r.payload]
    return len(audits) >= 2 and any(r.kind == "invalid" for r in got)
