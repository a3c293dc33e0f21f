"""The bus in one process (a peer session shared by two Bus objects), and its start-up and exit."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import msgspec
import pytest
import zenoh

from schemas.base import EchoReply, EchoRequest, Error, Heartbeat, Ping, Pong
from schemas.keys import HEARTBEAT, HEARTBEAT_ECHO, ping_route
from services.runtime.bus import Bus, BusUnavailable, RpcError, ServiceError
from services.runtime.codec import Codec, DecodeFailure, encoding_for
from services.runtime.config import BusConfig, ConfigError, zenoh_config
from tests.conftest import free_port, start_router, stop
from tests.waits import wait_until


@pytest.fixture
def pair() -> Iterator[tuple[Bus, Bus]]:
    session = zenoh.open(zenoh_config(BusConfig(service="test", mode="peer")))
    try:
        server = Bus.on_session(session, BusConfig(service="heartbeat", mode="peer"))
        client = Bus.on_session(session, BusConfig(service="executive", mode="peer"))
        yield server, client
        client.close()
        server.close()
    finally:
        session.close()


def test_publisher_refuses_the_wrong_type_and_foreign_state(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    with pytest.raises(TypeError, match="carries Heartbeat, not Ping"):
        server.publish(HEARTBEAT, Ping())
    with pytest.raises(ValueError, match="belongs to heartbeat"):
        client.publisher(HEARTBEAT)


def test_serving_another_services_route_is_refused(pair: tuple[Bus, Bus]) -> None:
    _, client = pair
    with pytest.raises(ValueError, match="belongs to heartbeat"):
        client.serve(HEARTBEAT_ECHO, lambda r: EchoReply(text="", seq=0))


def test_handler_bug_becomes_internal_error_and_serving_goes_on(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    calls = {"n": 0}

    def flaky(req: EchoRequest) -> EchoReply:
        calls["n"] += 1
        if req.text == "boom":
            raise ZeroDivisionError("division by zero")
        if req.text == "refuse":
            raise ServiceError(Error(code="infeasible", message="no"))
        return EchoReply(text=req.text, seq=calls["n"])

    server.serve(HEARTBEAT_ECHO, flaky)
    with pytest.raises(RpcError) as exc:
        client.call(HEARTBEAT_ECHO, EchoRequest(text="boom"))
    assert exc.value.error.code == "internal" and "ZeroDivisionError" in exc.value.error.message
    with pytest.raises(RpcError) as exc:
        client.call(HEARTBEAT_ECHO, EchoRequest(text="refuse"))
    assert exc.value.error.code == "infeasible" and exc.value.error.service == "heartbeat"
    assert client.call(HEARTBEAT_ECHO, EchoRequest(text="ok")) == EchoReply(text="ok", seq=3)


def test_wrong_reply_type_is_an_internal_error(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    server.serve(HEARTBEAT_ECHO, lambda r: Pong(service="x", payload="", uptime_s=0))  # type: ignore[arg-type,return-value]
    with pytest.raises(RpcError, match="returned Pong, expected EchoReply"):
        client.call(HEARTBEAT_ECHO, EchoRequest(text="a"))


def test_slow_handler_times_out_with_a_timeout_error_and_does_not_block_others(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    release = threading.Event()
    server.serve(HEARTBEAT_ECHO, lambda r: (release.wait(5), EchoReply(text="late", seq=0))[1])
    server.serve(ping_route("heartbeat"), lambda r: Pong(service="heartbeat", payload=r.payload, uptime_s=1.0))
    t0 = time.monotonic()
    with pytest.raises(RpcError) as exc:
        client.call(HEARTBEAT_ECHO, EchoRequest(text="a"), timeout_s=0.5)
    assert exc.value.error.code == "timeout" and "0.5 s" in exc.value.error.message
    assert 0.4 < time.monotonic() - t0 < 3.0
    assert client.call(ping_route("heartbeat"), Ping(payload="x")).payload == "x"  # another worker answers
    release.set()


def test_wildcard_query_reaches_the_one_matching_rpc(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    server.serve(ping_route("heartbeat"), lambda r: Pong(service="heartbeat", payload="w", uptime_s=0.0))
    replies = list(client.session.get("lab/*/rpc/ping", payload=b"{}", timeout=2))
    assert len(replies) == 1 and replies[0].ok is not None
    assert msgspec.json.decode(replies[0].ok.payload.to_bytes(), type=Pong).payload == "w"


def test_typed_pub_sub_and_request_encoding(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    got: list[Heartbeat] = []
    encodings: list[str] = []
    client.subscribe(HEARTBEAT, got.append)
    raw = client.session.declare_subscriber(client.key(HEARTBEAT), lambda s: encodings.append(str(s.encoding)))
    for i in range(100):
        server.publish(HEARTBEAT, Heartbeat(seq=i, wall_time_ns=i))
    wait_until(lambda: len(got) >= 100 and len(encodings) >= 100, timeout_s=5, what="100 beats on both subscribers")
    raw.undeclare()
    assert [m.seq for m in got] == list(range(100))
    assert set(encodings) == {"application/json;Heartbeat@1"}


def test_codec_rejects_a_mismatched_schema_and_binary_payloads() -> None:
    c = Codec(EchoRequest, "lab/heartbeat/rpc/echo")
    assert c.decode(b'{"text":"a"}\n', None) == EchoRequest(text="a")  # zenoh-cli keeps the newline
    assert c.decode(b'{"text":"a"}', "zenoh/bytes") == EchoRequest(text="a")
    assert c.decode(b'{"text":"a"}', encoding_for(EchoRequest)) == EchoRequest(text="a")
    with pytest.raises(DecodeFailure, match="expected EchoRequest@1, got Ping@1"):
        c.decode(b'{"text":"a"}', encoding_for(Ping))
    with pytest.raises(DecodeFailure, match="got encoding image/png"):
        c.decode(b"\x89PNG", "image/png")


def test_config_from_env_names_the_bad_variable() -> None:
    cfg = BusConfig.from_env("sim", {"AUTOCHEM_ZENOH_ENDPOINT": "tcp/router:7447", "AUTOCHEM_BUS_ROOT": "lab2/"})
    assert (cfg.endpoint, cfg.root, cfg.mode) == ("tcp/router:7447", "lab2", "client")
    with pytest.raises(ConfigError, match="AUTOCHEM_ZENOH_ENDPOINT"):
        BusConfig.from_env("sim", {"AUTOCHEM_ZENOH_ENDPOINT": "router:7447"})
    with pytest.raises(ConfigError, match="AUTOCHEM_CONNECT_TIMEOUT_S"):
        BusConfig.from_env("sim", {"AUTOCHEM_CONNECT_TIMEOUT_S": "soon"})
    with pytest.raises(ConfigError, match="AUTOCHEM_ZENOH_MODE"):
        BusConfig.from_env("sim", {"AUTOCHEM_ZENOH_MODE": "server"})


def test_open_retries_until_the_router_comes_up(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="autochem.bus")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    holder: dict[str, Bus] = {}
    t = threading.Thread(target=lambda: holder.setdefault(
        "bus", Bus.open(BusConfig(service="executive", endpoint=endpoint, connect_timeout_s=15))))
    t.start()
    # the first attempt has failed: Bus.open says so once it starts waiting
    wait_until(lambda: any(f"waiting for the router at {endpoint}" in r.getMessage() for r in caplog.records),
               timeout_s=10, what="Bus.open's first failed attempt")
    assert "bus" not in holder
    router = start_router(port)
    try:
        t.join(15)
        assert "bus" in holder, "Bus.open did not connect once the router was up"
        holder["bus"].close()
    finally:
        stop(router.proc)
    connected = [r.getMessage() for r in caplog.records if r.getMessage().startswith(f"connected to {endpoint}")]
    assert len(connected) == 1, connected  # logged only when it took more than one attempt


def test_open_gives_up_with_a_clear_error() -> None:
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(BusUnavailable, match=f"no Zenoh router answered at tcp/127.0.0.1:{port} within 0.5 s"):
        Bus.open(BusConfig(service="executive", endpoint=f"tcp/127.0.0.1:{port}", connect_timeout_s=0.5))
    assert time.monotonic() - t0 < 3


EXIT_SCRIPT = """
import sys
from schemas.keys import HEARTBEAT, HEARTBEAT_ECHO
from schemas.base import EchoReply
from services.runtime.bus import Bus
from services.runtime.config import BusConfig
bus = Bus.open(BusConfig(service="heartbeat", endpoint=sys.argv[1]))
bus.subscribe(HEARTBEAT, print)
bus.serve(HEARTBEAT_ECHO, lambda r: EchoReply(text=r.text, seq=0))
bus.declare_alive()
with bus:
    pass
print("closed")
"""


def test_a_process_with_callbacks_exits_promptly() -> None:
    router = start_router()
    try:
        out = subprocess.run([sys.executable, "-c", EXIT_SCRIPT, router.endpoint], capture_output=True,
                             text=True, timeout=20)
        assert out.returncode == 0 and "closed" in out.stdout, out.stderr
    finally:
        stop(router.proc)


def test_service_without_a_router_exits_with_code_3() -> None:
    env = dict(os.environ, AUTOCHEM_ZENOH_ENDPOINT=f"tcp/127.0.0.1:{free_port()}", AUTOCHEM_CONNECT_TIMEOUT_S="0.5")
    out = subprocess.run([sys.executable, "-m", "services.heartbeat"], env=env, capture_output=True, text=True,
                         timeout=20)
    assert out.returncode == 3 and "no Zenoh router answered" in out.stderr
    env["AUTOCHEM_HEARTBEAT_HZ"] = "fast"
    env["AUTOCHEM_CONNECT_TIMEOUT_S"] = "x"
    out = subprocess.run([sys.executable, "-m", "services.heartbeat"], env=env, capture_output=True, text=True,
                         timeout=20)
    assert out.returncode == 2 and "AUTOCHEM_CONNECT_TIMEOUT_S" in out.stderr
