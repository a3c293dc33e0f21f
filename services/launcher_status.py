"""The launcher on the bus: it serves its services' state on ``launcher/rpc/status`` and publishes it
on ``launcher/state/services`` when it changes, so ``python -m services ps`` (and a recording) can
see a service the launcher has given up on."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from schemas.base import Pong
from schemas.keys import ping_route
from schemas.launcher import SERVICES_STATE, STATUS, LauncherStatus, LauncherStatusRequest, WatchedService
from services.runtime.bus import Bus, BusUnavailable, RpcError
from services.runtime.config import BusConfig

log = logging.getLogger("autochem.launcher")


class StatusBus:
    """The launcher's own bus session; ``snapshot()`` gives the current state (called on bus threads)."""

    def __init__(self, bus: Bus, snapshot: Callable[[], tuple[WatchedService, ...]]) -> None:
        self._bus = bus
        self._snapshot = snapshot
        self._t0 = time.monotonic()
        self._pub = bus.publisher(SERVICES_STATE)
        bus.serve(STATUS, lambda _req: self.status(), dedicated=True)
        bus.serve(ping_route("launcher"), lambda req: Pong(service="launcher", payload=req.payload,
                                                           uptime_s=round(time.monotonic() - self._t0, 3)),
                  dedicated=True)

    @classmethod
    def open(cls, config: BusConfig, snapshot: Callable[[], tuple[WatchedService, ...]]) -> StatusBus | None:
        """Join the bus as ``config`` says (the launcher's identity); None (and a log line) when no
        router answers."""
        try:
            bus = Bus.open(config)
        except BusUnavailable as exc:
            log.warning("the launcher will not publish its state: %s", exc)
            return None
        return cls(bus, snapshot)

    def status(self) -> LauncherStatus:
        return LauncherStatus(services=self._snapshot(), uptime_s=round(time.monotonic() - self._t0, 3))

    def publish(self) -> None:
        self._pub.put(self.status())

    def close(self) -> None:
        self._bus.close()


def query_status(bus: Bus, timeout_s: float = 1.0) -> tuple[WatchedService, ...] | None:
    """The launcher's view of its services, or None when no launcher answers on this bus."""
    try:
        reply: LauncherStatus = bus.call(STATUS, LauncherStatusRequest(), timeout_s=timeout_s)
    except RpcError:
        return None
    return reply.services
