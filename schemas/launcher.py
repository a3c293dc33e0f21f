"""Messages of the local launcher (``python -m services up``): the state of every service it runs.

The launcher watches each service's health after start-up and restarts it within a budget; it
serves that state on ``launcher/rpc/status`` (read by ``python -m services ps``) and publishes it on
``launcher/state/services`` whenever it changes, so a recording keeps it too.
"""

from __future__ import annotations

from typing import Literal

import msgspec

from schemas.base import Header, Message
from schemas.keys import Route

WatchState = Literal["starting", "running", "unhealthy", "restarting", "exhausted", "stopped"]
"""``running``: up, last healthcheck passed (or none); ``unhealthy``: its last healthcheck failed;
``restarting``: exited or hung, waiting for its back-off; ``exhausted``: the restart budget is used
up and it stays down; ``stopped``: exited under a ``restart: no`` policy, or stopped by the launcher."""


class WatchedService(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One service as the launcher sees it.

    pid: its process id (0 when not running); restarts: restarts used from the budget since it was
    last stable; budget: the most restarts it gets; failures: healthchecks failed in a row;
    detail: the last event in words (an exit code, a failed healthcheck, why it was given up).
    """

    name: str
    state: WatchState
    pid: int = 0
    restarts: int = 0
    budget: int = 0
    failures: int = 0
    detail: str = ""


class LauncherStatusRequest(Message, frozen=True, kw_only=True):
    """Request of ``launcher/rpc/status``: no fields."""


class LauncherStatus(Message, frozen=True, kw_only=True):
    """The launcher's services, in start order; ``uptime_s`` of the launcher itself, s."""

    header: Header = Header()
    services: tuple[WatchedService, ...]
    uptime_s: float


STATUS = Route("launcher", "rpc", "status", LauncherStatusRequest, LauncherStatus,
               doc="the services the local launcher runs, their health and restart budget")
SERVICES_STATE = Route("launcher", "state", "services", LauncherStatus, doc="the same, on every change")

ROUTES: tuple[Route, ...] = (STATUS, SERVICES_STATE)
