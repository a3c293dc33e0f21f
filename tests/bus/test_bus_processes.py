"""The bus over a real loopback router, with the service in a separate process."""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest

from schemas.base import EchoReply, EchoRequest, Error, Ping
from schemas.keys import HEARTBEAT, HEARTBEAT_CMD, HEARTBEAT_ECHO, HEARTBEAT_SAID, error_route, ping_route
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig
from services.runtime.local import wait_alive
from tests.conftest import Router, spawn, stop
from tests.waits import wait_heard, wait_subscribed, wait_until


@pytest.fixture
def heartbeat(router: Router) -> Iterator[subprocess.Popen[bytes]]:
    p = spawn("services.heartbeat", router, AUTOCHEM_HEARTBEAT_HZ="20")
    yield p
    assert stop(p) == 0, "heartbeat did not exit cleanly on SIGTERM"


@pytest.fixture
def client(router: Router, heartbeat: subprocess.Popen[bytes]) -> Iterator[Bus]:
    with Bus.open(BusConfig(service="executive", endpoint=router.endpoint)) as bus:
        wait_alive(bus, "heartbeat", heartbeat, timeout_s=15)
        yield bus


def raw_get(bus: Bus, key: str, payload: bytes) -> tuple[str, bytes]:
    """One query with untyped bytes, as a foreign client would send; ('ok'|'err', payload)."""
    replies = list(bus.session.get(key, payload=payload, timeout=5))
    assert len(replies) == 1, f"expected exactly one reply on {key}, got {len(replies)}"
    r = replies[0]
    return ("ok", r.ok.payload.to_bytes()) if r.ok is not None else ("err", r.err.payload.to_bytes())


def test_typed_rpc_round_trip(client: Bus) -> None:
    reply = client.call(HEARTBEAT_ECHO, EchoRequest(text="ab", repeat=3))
    assert reply == EchoReply(text="ababab", seq=1)
    assert client.call(HEARTBEAT_ECHO, EchoRequest(text="c")).seq == 2
    pong = client.call(ping_route("heartbeat"), Ping(payload="p"))
    assert pong.service == "heartbeat" and pong.payload == "p" and pong.uptime_s > 0


def test_typed_pub_sub(client: Bus) -> None:
    got: list[int] = []
    client.subscribe(HEARTBEAT, lambda m: got.append(m.seq))
    wait_until(lambda: len(got) >= 5, timeout_s=10, what="five beats")
    assert got == sorted(got) and len(set(got)) == len(got), f"beats out of order or repeated: {got}"


@pytest.mark.parametrize(
    ("payload", "code", "field", "needle"),
    [
        (b"{not json", "decode", None, "not valid JSON"),
        (b'{"repeat": 2}', "validation", "text", "missing required field `text`"),
        (b'{"text": "a", "repeat": "two"}', "validation", "repeat", "Expected `int`, got `str`"),
        (b'{"text": "a", "colour": "red"}', "validation", "colour", "unknown field `colour`"),
        (b'{"text": "a", "repeat": 0}', "invalid_request", "repeat", "repeat must be 1..1000"),
    ],
)
def test_bad_payload_gets_a_named_error_and_service_keeps_serving(
    client: Bus, payload: bytes, code: str, field: str | None, needle: str
) -> None:
    kind, body = raw_get(client, client.key(HEARTBEAT_ECHO), payload)
    assert kind == "err"
    err = json.loads(body)
    assert err["code"] == code and err["field"] == field and needle in err["message"]
    assert err["service"] == "heartbeat"
    assert client.call(HEARTBEAT_ECHO, EchoRequest(text="still here")).text == "still here"


def test_unknown_rpc_key_is_named_with_the_choices(client: Bus) -> None:
    kind, body = raw_get(client, "lab/heartbeat/rpc/reboot", b"{}")
    err = json.loads(body)
    assert kind == "err" and err["code"] == "unknown_method"
    assert "lab/heartbeat/rpc/reboot" in err["message"] and "echo, ping" in err["message"]


def test_typed_call_raises_rpc_error_with_the_service_error(client: Bus) -> None:
    with pytest.raises(RpcError) as exc:
        client.call(HEARTBEAT_ECHO, EchoRequest(text="a", repeat=5000))
    assert exc.value.error.code == "invalid_request" and exc.value.error.field == "repeat"


def test_call_to_a_service_that_is_down_is_unavailable_at_once(client: Bus) -> None:
    t0 = time.monotonic()
    with pytest.raises(RpcError) as exc:
        client.call(ping_route("planner"), Ping(), timeout_s=5)
    assert exc.value.error.code == "unavailable" and "planner" in exc.value.error.message
    assert time.monotonic() - t0 < 2.0


def test_bad_command_is_reported_on_the_error_event(client: Bus) -> None:
    errors: list[Error] = []
    said: list[EchoReply] = []
    client.subscribe(error_route("heartbeat"), errors.append)
    client.subscribe(HEARTBEAT_SAID, said.append)
    wait_heard(client, HEARTBEAT)  # the heartbeat knows both subscriptions
    wait_subscribed(client.session, client.key(HEARTBEAT_CMD))  # and this session knows its command's
    client.session.put(client.key(HEARTBEAT_CMD), b'{"txt": "typo"}')
    client.publish(HEARTBEAT_CMD, EchoRequest(text="fine"))
    wait_until(lambda: errors and said, timeout_s=5, what="the error event and the said event")
    assert errors and errors[0].code == "validation" and errors[0].field == "txt"
    assert [s.text for s in said] == ["fine"]


ZENOH = shutil.which("zenoh") or shutil.which("zenoh", path=str(pathlib.Path(sys.executable).parent))


@pytest.mark.skipif(ZENOH is None, reason="zenoh-cli is a dev dependency: pip install -e '.[dev]'")
def test_zenoh_cli_json_get_and_put(router: Router, client: Bus) -> None:
    assert ZENOH is not None
    cli = [ZENOH, "--mode", "client", "--connect", router.endpoint, "--cfg", "scouting/multicast/enabled:false"]
    out = subprocess.run(cli + ["get", "-s", "lab/heartbeat/rpc/echo", "-v", '{"text": "cli", "repeat": 2}',
                                "--decoder", "json"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1])["text"] == "clicli"

    said: list[EchoReply] = []
    done = threading.Event()
    client.subscribe(HEARTBEAT_SAID, lambda m: (said.append(m), done.set()))
    wait_heard(client, HEARTBEAT)
    out = subprocess.run(cli + ["put", "-k", "lab/heartbeat/cmd/say", "-v", '{"text": "typed by hand"}'],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert done.wait(5) and said[0].text == "typed by hand"
