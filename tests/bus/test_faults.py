"""A service that dies or hangs mid-call: the caller learns of it within one lease, not at its time-out.

The service is a child process on a real loopback router: a handler that never answers in time
(``heartbeat/rpc/echo`` sleeping), and an action that accepts and never finishes (``skills/rpc/stir``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from schemas import skills as sk
from schemas.base import EchoRequest
from schemas.keys import HEARTBEAT_ECHO
from services.runtime.abort import abortable
from services.runtime.action import ActionClient
from services.runtime.bus import Bus, RpcError
from services.runtime.config import DEFAULT_LEASE_MS, BusConfig
from services.runtime.watch import AliveWatch
from tests.conftest import Router
from tests.waits import wait_until

CALL_TIMEOUT_S = 30.0
"""Far above a lease: a call that ends well before it ended because the service went away."""

CHILD = textwrap.dedent("""
    import sys, threading, time
    from schemas import skills as sk
    from schemas.base import EchoReply
    from schemas.keys import HEARTBEAT_ECHO
    from services.runtime.bus import Bus
    from services.runtime.config import BusConfig
    service = sys.argv[2]
    with Bus.open(BusConfig(service=service, endpoint=sys.argv[1])) as bus:
        if service == "heartbeat":
            bus.serve(HEARTBEAT_ECHO, lambda r: (time.sleep(60), EchoReply(text="late", seq=0))[1])
        else:
            bus.serve(sk.STIR, lambda r: sk.Accepted(goal_id="g", skill="stir"))  # and never a done
        bus.declare_alive()
        print("ready", flush=True)
        threading.Event().wait(120)
""")


def child(router: Router, service: str) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-c", CHILD, router.endpoint, service], stdout=subprocess.PIPE, text=True,
                         env={**os.environ, "AUTOCHEM_LOG_LEVEL": "WARNING"})
    assert p.stdout is not None and p.stdout.readline().strip() == "ready"
    return p


@pytest.fixture
def bus(router: Router) -> Iterator[Bus]:
    with Bus.open(BusConfig(service="executive", endpoint=router.endpoint)) as b:
        yield b


def call_in_background(bus: Bus, abort: threading.Event | None = None) -> tuple[threading.Thread, dict[str, Any]]:
    out: dict[str, Any] = {}

    def go() -> None:
        t0 = time.monotonic()
        try:
            if abort is None:
                bus.call(HEARTBEAT_ECHO, EchoRequest(text="x"), timeout_s=CALL_TIMEOUT_S)
            else:
                with abortable(abort):
                    bus.call(HEARTBEAT_ECHO, EchoRequest(text="x"), timeout_s=CALL_TIMEOUT_S)
            out["error"] = None
        except RpcError as exc:
            out["error"] = exc.error
        out["took_s"] = time.monotonic() - t0

    th = threading.Thread(target=go)
    th.start()
    return th, out


def in_flight(bus: Bus, watch: AliveWatch, service: str) -> None:
    wait_until(lambda: watch.alive(service), timeout_s=10, what=f"{service}'s liveliness token")


@pytest.mark.parametrize("fault", ["kill", "stop"])
def test_a_call_to_a_service_that_dies_or_hangs_ends_unavailable_within_a_lease(router: Router, bus: Bus,
                                                                                fault: str) -> None:
    watch = AliveWatch(bus)
    lost: list[str] = []
    watch.on_lost(lost.append)
    p = child(router, "heartbeat")
    try:
        in_flight(bus, watch, "heartbeat")
        th, out = call_in_background(bus)
        wait_until(lambda: th.is_alive(), timeout_s=5, what="the call to start")
        time.sleep(0.3)  # the query is at the handler, which sleeps: nothing else marks that moment
        p.send_signal(signal.SIGKILL if fault == "kill" else signal.SIGSTOP)
        th.join(CALL_TIMEOUT_S + 10)
        err = out["error"]
        assert err is not None and err.code == "unavailable", out
        assert "heartbeat" in err.message
        assert float(out["took_s"]) < CALL_TIMEOUT_S / 3, f"the call waited {out['took_s']:.1f} s"
        wait_until(lambda: "heartbeat" in lost, timeout_s=5, what="the watch to see heartbeat go")
        assert not watch.alive("heartbeat")
        if fault == "stop":  # a hang that clears: the token comes back
            p.send_signal(signal.SIGCONT)
            wait_until(lambda: watch.alive("heartbeat"), timeout_s=10, what="heartbeat's token after SIGCONT")
    finally:
        p.kill()
        p.wait(10)


def test_an_abortable_call_ends_cancelled_once_its_event_is_set(router: Router, bus: Bus) -> None:
    watch = AliveWatch(bus)
    p = child(router, "heartbeat")
    try:
        in_flight(bus, watch, "heartbeat")
        abort = threading.Event()
        th, out = call_in_background(bus, abort)
        time.sleep(0.3)
        abort.set()
        th.join(CALL_TIMEOUT_S + 10)
        err = out["error"]
        assert err is not None and err.code == "cancelled", out
        assert float(out["took_s"]) < CALL_TIMEOUT_S / 3
    finally:
        p.kill()
        p.wait(10)


def test_an_action_wait_ends_unavailable_when_its_server_goes(router: Router, bus: Bus) -> None:
    watch = AliveWatch(bus)
    actions = ActionClient(bus, sk.DONE, watch)
    p = child(router, "skills")
    out: dict[str, Any] = {}
    try:
        in_flight(bus, watch, "skills")

        def go() -> None:
            try:
                actions.run(sk.STIR, sk.StirGoal(vessel="beaker_A", rpm=300, time_s=5), timeout_s=CALL_TIMEOUT_S)
            except RpcError as exc:
                out["error"] = exc.error
        th = threading.Thread(target=go)
        t0 = time.monotonic()
        th.start()
        time.sleep(0.5)  # accepted; the done never comes
        p.send_signal(signal.SIGKILL)
        th.join(CALL_TIMEOUT_S + 10)
        took = time.monotonic() - t0
        err = out.get("error")
        assert err is not None and err.code == "unavailable" and err.service == "skills", out
        assert "went away" in err.message
        assert took < CALL_TIMEOUT_S / 3, f"the action waited {took:.1f} s"
    finally:
        p.kill()
        p.wait(10)


def test_the_lease_is_short_by_default() -> None:
    # Zenoh's own default lease is 10 s, so a hung process held every call to it for 10 s
    assert DEFAULT_LEASE_MS <= 1000
    assert BusConfig.from_env("x", {"AUTOCHEM_BUS_LEASE_MS": "2500"}).lease_ms == 2500
    with pytest.raises(ValueError, match="AUTOCHEM_BUS_LEASE_MS"):
        BusConfig.from_env("x", {"AUTOCHEM_BUS_LEASE_MS": "soon"})
    with pytest.raises(ValueError, match="AUTOCHEM_BUS_LEASE_MS"):
        BusConfig.from_env("x", {"AUTOCHEM_BUS_LEASE_MS": "5"})
