"""Log lines escape control characters, so text from a message cannot forge a record or a terminal sequence."""

from __future__ import annotations

import logging
import re

from schemas.base import EchoReply, EchoRequest
from schemas.keys import HEARTBEAT_CMD, HEARTBEAT_SAID
from services.runtime.bus import Bus
from services.runtime.config import BusConfig
from services.runtime.local import wait_alive
from services.runtime.log import _Formatter, escape, request_context
from tests.conftest import Router, spawn, stop
from tests.waits import wait_subscribed, wait_until

FORGED = "hi\n12:00:00.000 ERROR   svc=sim req=- arm collided\r\x1b[31mred\x1b[0m\u2028x\x85y"
RECORD = re.compile(r"^\d\d:\d\d:\d\d\.\d{3} ")


def test_escape_writes_every_control_character_as_an_escape() -> None:
    assert escape("a\nb\rc\x1bd\x00e\x7ff\x85g\u2028h\ti") == "a\\nb\\rc\\x1bd\\x00e\\x7ff\\x85g\\u2028h\ti"
    assert escape("plain text, ünïcode °C") == "plain text, ünïcode °C"


def _format(msg: str, *args: object, exc: bool = False) -> str:
    rec = logging.LogRecord("autochem.heartbeat", logging.INFO, __file__, 1, msg, args, None)
    if exc:
        try:
            raise ValueError("bad\nERROR forged")
        except ValueError:
            import sys

            rec.exc_info = sys.exc_info()
    return _Formatter("heartbeat").format(rec)


def test_a_record_from_message_text_stays_one_line() -> None:
    with request_context("id\n00:00:00.000 ERROR"):
        line = _format("say: %s", FORGED)
    assert "\n" not in line and "\r" not in line and "\x1b" not in line and "\u2028" not in line
    assert "say: hi\\n12:00:00.000 ERROR" in line and "req=id\\n00:00:00.000 ERROR" in line


def test_traceback_lines_are_indented_and_escaped() -> None:
    lines = _format("rpc failed", exc=True).split("\n")
    assert RECORD.match(lines[0]) and len(lines) > 2
    assert all(x.startswith("    ") for x in lines[1:]), lines
    assert any("bad\\nERROR forged" in x for x in lines)


def test_a_newline_in_a_say_text_prints_one_line(router: Router) -> None:
    p = spawn("services.heartbeat", router)
    try:
        with Bus.open(BusConfig(service="executive", endpoint=router.endpoint)) as bus:
            wait_alive(bus, "heartbeat", p, timeout_s=20)
            said: list[EchoReply] = []
            bus.subscribe(HEARTBEAT_SAID, said.append)
            pub = bus.publisher(HEARTBEAT_CMD)
            wait_subscribed(bus.session, bus.key(HEARTBEAT_CMD))
            pub.put(EchoRequest(text=FORGED))
            wait_until(lambda: said, timeout_s=10, what="the said event")
            assert said[0].text == FORGED
    finally:
        assert stop(p) == 0
    assert p.stdout is not None
    out = p.stdout.read().decode()
    say = [x for x in out.splitlines() if "say:" in x]
    assert len(say) == 1 and "say: hi\\n12:00:00.000 ERROR   svc=sim" in say[0] and "\\x1b[31mred" in say[0]
    assert all(RECORD.match(x) for x in out.splitlines() if x), out
    assert not [x for x in out.splitlines() if "svc=sim" in x and "say:" not in x]
