"""The bus's limits: request and reply sizes, per-caller rates, and a ping that a busy pool cannot starve."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
import zenoh

from schemas.base import EchoReply, EchoRequest, Error, Ping, Pong, RpcAudit
from schemas.keys import HEARTBEAT_CMD, HEARTBEAT_ECHO, RateLimit, audit_route, error_route, ping_route
from services.heartbeat.__main__ import MAX_ECHO_CHARS, echo
from services.runtime.bus import Bus, RpcError, ServiceError
from services.runtime.config import BusConfig, ConfigError, zenoh_config
from services.runtime.limits import BusLimits, DropLog, RateLimiter, RouteLimits
from tests.conftest import Router
from tests.waits import wait_until

ECHO = HEARTBEAT_ECHO.rel


@contextmanager
def _pair(limits: BusLimits) -> Iterator[tuple[Bus, Bus]]:
    session = zenoh.open(zenoh_config(BusConfig(service="test", mode="peer")))
    try:
        server = Bus.on_session(session, BusConfig(service="heartbeat", mode="peer"), limits=limits)
        client = Bus.on_session(session, BusConfig(service="executive", mode="peer"))
        yield server, client
        client.close()
        server.close()
    finally:
        session.close()


@pytest.fixture
def small() -> Iterator[tuple[Bus, Bus]]:
    """A server whose echo takes at most 100 request bytes and sends at most 60 reply bytes."""
    with _pair(BusLimits(routes={ECHO: RouteLimits(max_request_bytes=100, max_reply_bytes=60)})) as pair:
        yield pair


def test_a_request_over_the_route_limit_gets_too_large_naming_route_and_sizes(small: tuple[Bus, Bus]) -> None:
    server, client = small
    calls: list[str] = []
    server.serve(HEARTBEAT_ECHO, lambda r: (calls.append(r.text), EchoReply(text=r.text, seq=1))[1])
    with pytest.raises(RpcError) as exc:
        client.call(HEARTBEAT_ECHO, EchoRequest(text="x" * 200))
    err = exc.value.error
    assert err.code == "too_large" and err.service == "heartbeat"
    assert "heartbeat/rpc/echo" in err.message and "222 bytes" in err.message and "at most 100" in err.message
    assert calls == [], "the handler ran on a request over the limit"
    assert client.call(HEARTBEAT_ECHO, EchoRequest(text="ok")).text == "ok"


def test_a_reply_over_the_route_limit_is_refused_with_too_large(small: tuple[Bus, Bus]) -> None:
    server, client = small
    server.serve(HEARTBEAT_ECHO, lambda r: EchoReply(text=r.text * 10, seq=1))
    with pytest.raises(RpcError) as exc:
        client.call(HEARTBEAT_ECHO, EchoRequest(text="abcdefgh"))
    assert exc.value.error.code == "too_large"
    assert "the reply is 99 bytes; this route sends at most 60" in exc.value.error.message


def test_echo_caps_the_reply_that_repeat_would_multiply() -> None:
    with pytest.raises(ServiceError) as exc:
        echo(EchoRequest(text="x" * 100_000, repeat=1000), 1)
    assert exc.value.error.code == "too_large" and exc.value.error.field == "repeat"
    assert "100000000 characters" in exc.value.error.message
    text = "x" * (MAX_ECHO_CHARS // 1000)
    assert len(echo(EchoRequest(text=text, repeat=1000), 1).text) == len(text) * 1000 <= MAX_ECHO_CHARS
    with pytest.raises(ServiceError, match="at most 65536"):
        echo(EchoRequest(text=text + "x", repeat=1000), 1)


def test_the_token_bucket_refills_at_its_rate() -> None:
    now = [100.0]
    rl = RateLimiter(clock=lambda: now[0])
    rate = RateLimit(per_s=2.0, burst=3)
    assert [rl.take("r", "a", rate) for _ in range(3)] == [0.0, 0.0, 0.0]
    assert rl.take("r", "a", rate) == pytest.approx(0.5)
    assert rl.take("r", "b", rate) == 0.0, "another caller has its own bucket"
    now[0] += 0.5
    assert rl.take("r", "a", rate) == 0.0 and rl.take("r", "a", rate) > 0
    now[0] += 60
    assert [rl.take("r", "a", rate) for _ in range(4)][-1] > 0, "the bucket holds at most its burst"


def test_rpcs_over_the_rate_get_rate_limited_and_the_handler_does_not_run() -> None:
    limits = BusLimits(routes={ECHO: RouteLimits(rate=RateLimit(per_s=0.01, burst=3))})
    with _pair(limits) as (server, client):
        ran: list[int] = []
        server.serve(HEARTBEAT_ECHO, lambda r: (ran.append(1), EchoReply(text=r.text, seq=len(ran)))[1])
        assert [client.call(HEARTBEAT_ECHO, EchoRequest(text="m")).seq for _ in range(3)] == [1, 2, 3]
        codes = []
        for _ in range(20):
            try:
                client.call(HEARTBEAT_ECHO, EchoRequest(text="m"))
                codes.append("ok")
            except RpcError as exc:
                codes.append(exc.error.code)
                assert "over 0.01 calls/s (burst 3); retry in" in exc.error.message
        assert codes == ["rate_limited"] * 20 and len(ran) == 3


def test_commands_over_the_rate_are_dropped_counted_and_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    limits = BusLimits(routes={HEARTBEAT_CMD.rel: RouteLimits(rate=RateLimit(per_s=0.01, burst=5))})
    caplog.set_level(logging.WARNING, logger="autochem.bus")
    with _pair(limits) as (server, client):
        got: list[str] = []
        server.subscribe(HEARTBEAT_CMD, lambda m: got.append(m.text))
        pub = client.publisher(HEARTBEAT_CMD)
        for i in range(50):
            pub.put(EchoRequest(text=str(i)))
        key = (HEARTBEAT_CMD.rel, "rate_limited")
        wait_until(lambda: server.drops.total.get(key) == 45, timeout_s=10, what="45 counted drops")
        assert got == ["0", "1", "2", "3", "4"]
        lines = [r.getMessage() for r in caplog.records if "dropped" in r.getMessage()]
        assert lines == ["dropped 1 payload(s) on heartbeat/cmd/say (rate_limited; 1 in all)"]


def test_a_command_over_the_size_limit_is_dropped_and_reported_once_per_interval() -> None:
    limits = BusLimits(routes={HEARTBEAT_CMD.rel: RouteLimits(max_request_bytes=50)})
    with _pair(limits) as (server, client):
        got: list[str] = []
        errors: list[Error] = []
        server.subscribe(HEARTBEAT_CMD, lambda m: got.append(m.text))
        client.subscribe(error_route("heartbeat"), errors.append)
        pub = client.publisher(HEARTBEAT_CMD)
        for text in ("x" * 100, "y" * 100, "small", "z" * 100):
            pub.put(EchoRequest(text=text))
        wait_until(lambda: got == ["small"] and server.drops.total.get((HEARTBEAT_CMD.rel, "too_large")) == 3,
                   timeout_s=10, what="one delivery and three counted drops")
        wait_until(lambda: errors, timeout_s=10, what="the too_large error event")
        assert len(errors) == 1 and errors[0].code == "too_large" and errors[0].service == "heartbeat"
        assert errors[0].message == ("lab/heartbeat/cmd/say: a payload of 122 bytes is over the route's limit of "
                                     "50 bytes; dropped")


def test_drop_log_reports_what_it_held_back_at_the_next_interval(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    log = logging.getLogger("test.drops")
    caplog.set_level(logging.WARNING, logger="test.drops")
    d = DropLog(log, clock=lambda: now[0], interval_s=5.0)
    for _ in range(10):
        d.drop("sim/cmd/path_velocity", "rate_limited")
    now[0] = 6.0
    d.drop("sim/cmd/path_velocity", "rate_limited")
    assert [r.getMessage() for r in caplog.records] == [
        "dropped 1 payload(s) on sim/cmd/path_velocity (rate_limited; 1 in all)",
        "dropped 10 payload(s) on sim/cmd/path_velocity (rate_limited; 11 in all)"]


def test_ping_answers_while_every_rpc_worker_is_busy() -> None:
    with _pair(BusLimits()) as (server, client):
        release = threading.Event()
        started: list[int] = []

        def slow(r: EchoRequest) -> EchoReply:
            started.append(1)
            release.wait(20)
            return EchoReply(text=r.text, seq=0)

        server.serve(HEARTBEAT_ECHO, slow)
        server.serve(ping_route("heartbeat"), lambda r: Pong(service="heartbeat", payload=r.payload, uptime_s=1.0),
                     dedicated=True)
        callers = [threading.Thread(target=lambda: _swallow(client), daemon=True) for _ in range(6)]
        for t in callers:
            t.start()
        try:
            wait_until(lambda: len(started) == 4, timeout_s=10, what="all four rpc workers busy")
            assert client.call(ping_route("heartbeat"), Ping(payload="hc"), timeout_s=2.0).payload == "hc"
        finally:
            release.set()
        for t in callers:
            t.join(20)


def _swallow(client: Bus) -> None:
    try:
        client.call(HEARTBEAT_ECHO, EchoRequest(text="slow"), timeout_s=30)
    except RpcError:
        pass


def test_each_caller_session_has_its_own_bucket_and_the_audit_names_it(router: Router) -> None:
    limits = BusLimits(routes={ECHO: RouteLimits(rate=RateLimit(per_s=0.01, burst=2))})
    cfg = BusConfig(service="heartbeat", endpoint=router.endpoint)
    with Bus.open(cfg, limits=limits) as server, Bus.open(cfg.with_service("executive")) as a, \
            Bus.open(cfg.with_service("skills")) as b:
        audits: list[RpcAudit] = []
        a.subscribe(audit_route("heartbeat"), audits.append)
        server.serve(HEARTBEAT_ECHO, lambda r: EchoReply(text=r.text, seq=1))
        wait_until(lambda: _answers(a), timeout_s=10, what="the server's rpc reaching the router")
        # _answers spent one token of a's bucket
        a.call(HEARTBEAT_ECHO, EchoRequest(text="a2"))
        with pytest.raises(RpcError, match="rate_limited"):
            a.call(HEARTBEAT_ECHO, EchoRequest(text="a3"))
        assert b.call(HEARTBEAT_ECHO, EchoRequest(text="b1")).text == "b1"
        assert len(list(b.session.get("lab/heartbeat/rpc/nope", payload=b'{"x": 1}', timeout=5))) == 1
        wait_until(lambda: len(audits) >= 5, timeout_s=10, what="five audit records")
        (nope,) = [x for x in audits if x.route == "heartbeat/rpc/nope"]
        assert nope.outcome == "unknown_method" and nope.caller == "" and nope.request == '{"x": 1}'
        by_text = {x.request.split('"text":"')[1].split('"')[0]: x for x in audits if x is not nope}
        assert by_text["a3"].outcome == "rate_limited" and by_text["a2"].outcome == "ok"
        assert by_text["a2"].caller == str(a.session.zid()) and by_text["b1"].caller == str(b.session.zid())
        assert by_text["a2"].reply.startswith('{"text":"a2"') and by_text["a2"].route == ECHO
        assert len(by_text["a2"].request_sha256) == 64 and by_text["a2"].request_bytes == len(by_text["a2"].request)


def _answers(bus: Bus) -> bool:
    try:
        bus.call(HEARTBEAT_ECHO, EchoRequest(text="a1"), timeout_s=1.0)
    except RpcError as exc:
        if exc.error.code == "unavailable":
            return False
        raise
    return True


def test_limits_from_env_name_the_bad_variable() -> None:
    lim = BusLimits.from_env({"AUTOCHEM_MAX_REQUEST_BYTES": "2048",
                              "AUTOCHEM_ROUTE_LIMITS": "heartbeat/rpc/echo:reply=99, sim/rpc/trajectory:rate=2/4,"
                                                       "skills/rpc/execute:rate=off"})
    from schemas import sim, skills

    assert lim.request_limit(HEARTBEAT_ECHO) == 2048 and lim.reply_limit(HEARTBEAT_ECHO) == 99
    assert lim.rate(sim.TRAJECTORY) == RateLimit(2.0, 4) and lim.rate(skills.EXECUTE) is None
    assert BusLimits.from_env({}).rate(skills.EXECUTE) == skills.EXECUTE.rate
    assert BusLimits.from_env({"AUTOCHEM_RATE_LIMITS": "off"}).rate(sim.TRAJECTORY) is None
    for env, needle in [({"AUTOCHEM_MAX_REPLY_BYTES": "lots"}, "AUTOCHEM_MAX_REPLY_BYTES='lots' is not"),
                        ({"AUTOCHEM_MAX_REQUEST_BYTES": "0"}, "AUTOCHEM_MAX_REQUEST_BYTES must be >= 1"),
                        ({"AUTOCHEM_ROUTE_LIMITS": "nope/rpc/x:request=1"}, "'nope/rpc/x' is not a key"),
                        ({"AUTOCHEM_ROUTE_LIMITS": "sim/rpc/stop:speed=1"}, "'speed' is not request, reply or rate"),
                        ({"AUTOCHEM_ROUTE_LIMITS": "sim/rpc/stop:rate=5"}, "is not <per second>/<burst>"),
                        ({"AUTOCHEM_RATE_LIMITS": "maybe"}, "AUTOCHEM_RATE_LIMITS must be on or off")]:
        with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace("[", r"\[")):
            BusLimits.from_env(env)


def test_the_key_table_rate_limits_what_moves_hardware_and_never_a_stop() -> None:
    from schemas.table import TABLE

    limited = {k for k, r in TABLE.items() if r.rate is not None}
    for k in ("sim/rpc/trajectory", "sim/rpc/gripper", "sim/rpc/tool", "sim/cmd/path_velocity",
              "skills/rpc/execute", "executive/rpc/run"):
        assert k in limited, k
    assert not {k for k in limited if k.endswith(("/stop", "/cancel", "/ping", "/status"))}
    frame_bytes = 1280 * 960 * 3  # the layout's cameras (models/lab_layout.json)
    assert BusLimits().request_limit(TABLE["sim/state/cam1"]) > frame_bytes
    assert BusLimits().request_limit(TABLE["sim/state/cam2"]) > frame_bytes
