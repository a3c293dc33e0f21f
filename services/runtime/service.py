"""The shell every service runs in: config, logging, bus, liveliness, health, ping, clean shutdown.

A service's ``main()`` is then only its own wiring:

    def main() -> int:
        return run_service("heartbeat", setup, summary="...", variables=(("AUTOCHEM_HEARTBEAT_HZ", "..."),))

where ``setup(ctx)`` declares the service's publishers, subscriptions and rpcs on ``ctx.bus`` and
returns an optional ``tick(ctx)`` callable that the loop calls every ``ctx.period_s``. The command
line is parsed first (``services.runtime.usage``): ``--help`` prints the usage, with ``variables``,
the bus's own variables and the exit codes, and exits 0 before any configuration is read or the
bus is opened.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from schemas.base import Health, Ping, Pong
from schemas.keys import health_route, ping_route
from services.runtime.bus import Bus, BusUnavailable
from services.runtime.config import BusConfig, ConfigError
from services.runtime.limits import BusLimits
from services.runtime.log import setup_logging
from services.runtime.usage import Variables, service_parser


@dataclass
class ServiceContext:
    """What a service's setup gets: its bus, its environment, a stop event and a logger."""

    bus: Bus
    env: Mapping[str, str]
    stop: threading.Event
    log: logging.Logger
    started: float = field(default_factory=time.monotonic)
    period_s: float = 1.0
    status: str = "ok"
    on_stop: list[Callable[[], None]] = field(default_factory=list)
    """Called, newest first, when the service stops and before the bus closes (stop your threads here)."""

    @property
    def uptime_s(self) -> float:
        return time.monotonic() - self.started


Tick = Callable[[ServiceContext], None]
Setup = Callable[[ServiceContext], Tick | None]

HEALTH_PERIOD_S = 1.0


def on_signals(fn: Callable[[], object], signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
    """Run ``fn`` on a fresh thread when one of ``signals`` arrives. Not in the handler itself: a
    handler runs in the main thread between two bytecodes, and one that sets a ``threading.Event``
    while the main thread is inside that event's ``wait`` needs the lock the main thread holds:
    seen as a heartbeat service that never exited after its launcher was killed (py-spy: the
    handler blocked in ``Event.set`` above ``Event.wait``)."""
    for sig in signals:
        signal.signal(sig, lambda *_: threading.Thread(target=fn, name="on-signal", daemon=True).start())


def run_service(name: str, setup: Setup, env: Mapping[str, str] | None = None, *, argv: Sequence[str] | None = None,
                summary: str = "", variables: Variables = ()) -> int:
    """Run service ``name`` until SIGINT/SIGTERM. Returns the process exit code.

    ``argv`` (default: the process's arguments) is parsed first: ``--help`` prints the usage
    (``summary``, ``variables`` and the bus's variables, the exit codes) and exits 0; an unknown
    argument exits 2 (argparse's SystemExit). Exit codes: 0 clean stop, 2 bad configuration,
    3 router unreachable.
    """
    service_parser(f"python -m services.{name}", summary or f"the {name} service",
                   variables).parse_args(sys.argv[1:] if argv is None else argv)
    env = dict(os.environ if env is None else env)
    try:
        cfg = BusConfig.from_env(name, env)
        limits = BusLimits.from_env(env)
    except ConfigError as exc:
        setup_logging(name).error("bad configuration: %s", exc)
        return 2
    log = setup_logging(name, cfg.log_level)
    stop = threading.Event()
    on_signals(stop.set)
    try:
        bus = Bus.open(cfg, limits=limits)
    except BusUnavailable as exc:
        log.error("%s", exc)
        return 3
    with bus:
        ctx = ServiceContext(bus=bus, env=env, stop=stop, log=log)
        try:
            tick = setup(ctx)
        except ConfigError as exc:
            log.error("bad configuration: %s", exc)
            return 2
        # ping answers only once setup is done, so a healthcheck never passes a half-started service
        bus.serve(ping_route(name), lambda req: _pong(ctx, req), dedicated=True)
        health = bus.publisher(health_route(name))
        bus.declare_alive()
        log.info("up: endpoint=%s root=%s pid=%d", cfg.endpoint, cfg.root, os.getpid())
        next_health = 0.0
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_health:
                health.put(Health(service=name, status=ctx.status, pid=os.getpid(),  # type: ignore[arg-type]
                                  uptime_s=round(ctx.uptime_s, 3)))
                next_health = now + HEALTH_PERIOD_S
            if tick is not None:
                tick(ctx)
            stop.wait(min(ctx.period_s, max(next_health - time.monotonic(), 0.0)))
        log.info("stopping")
        for fn in reversed(ctx.on_stop):
            try:
                fn()
            except Exception:
                log.exception("a stop hook failed")
    return 0


def _pong(ctx: ServiceContext, req: Ping) -> Pong:
    return Pong(service=ctx.bus.service, payload=req.payload, uptime_s=round(ctx.uptime_s, 3))
