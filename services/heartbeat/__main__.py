"""``python -m services.heartbeat``: publishes ``lab/heartbeat/state/beat``, serves ``rpc/echo``.

Environment: AUTOCHEM_HEARTBEAT_HZ (default 1), plus the bus variables of services.runtime.config.
"""

from __future__ import annotations

import itertools
import sys
import time

from schemas.base import EchoReply, EchoRequest, Error, Heartbeat
from schemas.keys import HEARTBEAT, HEARTBEAT_CMD, HEARTBEAT_ECHO, HEARTBEAT_SAID
from services.runtime import ConfigError, ServiceContext, ServiceError, run_service

MAX_REPEAT = 1000
MAX_ECHO_CHARS = 65536  # the longest reply text: repeat multiplies the request, so cap the product


def echo(req: EchoRequest, seq: int) -> EchoReply:
    """The echo core: ``text`` repeated ``repeat`` times. Raises ServiceError: ``invalid_request``
    for a ``repeat`` outside 1..MAX_REPEAT, ``too_large`` when the reply would pass MAX_ECHO_CHARS."""
    if not 1 <= req.repeat <= MAX_REPEAT:
        raise ServiceError(Error(code="invalid_request", field="repeat",
                                 message=f"repeat must be 1..{MAX_REPEAT}, got {req.repeat}"))
    if len(req.text) * req.repeat > MAX_ECHO_CHARS:
        raise ServiceError(Error(code="too_large", field="repeat",
                                 message=f"heartbeat/rpc/echo: {len(req.text)} characters x repeat {req.repeat} = "
                                 f"{len(req.text) * req.repeat} characters; the reply may have at most {MAX_ECHO_CHARS}"))
    return EchoReply(text=req.text * req.repeat, seq=seq)


def setup(ctx: ServiceContext) -> object:
    try:
        hz = float(ctx.env.get("AUTOCHEM_HEARTBEAT_HZ", "1"))
    except ValueError:
        raise ConfigError(f"AUTOCHEM_HEARTBEAT_HZ={ctx.env['AUTOCHEM_HEARTBEAT_HZ']!r} is not a number") from None
    if not 0 < hz <= 1000:
        raise ConfigError(f"AUTOCHEM_HEARTBEAT_HZ must be in (0, 1000], got {hz}")
    ctx.period_s = 1.0 / hz
    counter = itertools.count()
    echoes = itertools.count(1)
    beat = ctx.bus.publisher(HEARTBEAT)
    ctx.bus.serve(HEARTBEAT_ECHO, lambda req: echo(req, next(echoes)))
    said = ctx.bus.publisher(HEARTBEAT_SAID)
    says = itertools.count(1)

    def on_say(msg: EchoRequest) -> None:
        ctx.log.info("say: %s", msg.text)
        said.put(EchoReply(text=msg.text, seq=next(says)))

    ctx.bus.subscribe(HEARTBEAT_CMD, on_say)

    def tick(_: ServiceContext) -> None:
        beat.put(Heartbeat(seq=next(counter), wall_time_ns=time.time_ns()))

    return tick


def main() -> int:
    return run_service("heartbeat", setup, summary="publishes lab/heartbeat/state/beat, serves rpc/echo",  # type: ignore[arg-type]
                       variables=(("AUTOCHEM_HEARTBEAT_HZ", "the beat rate, in (0, 1000] (default 1)"),))


if __name__ == "__main__":
    sys.exit(main())
