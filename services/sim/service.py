"""The sim service shell: the lab's routes (``schemas/sim.py``) over the sim thread (``loop.py``).

    python -m services.sim

Environment: ``services/sim/config.py`` (AUTOCHEM_SIM_RTF, AUTOCHEM_SIM_SEED, AUTOCHEM_SIM_CAMERA_HZ,
AUTOCHEM_SIM_CALIBRATION) plus the bus variables of ``services.runtime.config``.

Every rpc hands its work to the sim thread and waits for the answer; a command the lab refuses
replies a typed Error naming what is wrong (``SimError`` -> ``Error``). ``cmd/wrist_velocity`` has no
reply, so a refused one is reported on ``sim/event/error``. When the skills service, the only one that
commands the lab, drops its liveliness token, the arm, the pump and the hotplate stop.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, TypeVar, cast, get_args

from schemas.base import Error, ErrorCode, Message
from schemas.keys import Route
from schemas.sim import (
    CAPTURE,
    DISPENSE,
    DISPENSE_STOP,
    DRAIN,
    GRIPPER,
    HOTPLATE,
    MANIFEST,
    PATH_VELOCITY,
    POSES,
    RESET,
    ROUTES,
    STOP,
    SUCTION,
    TOOL_CHANGE,
    TRAJECTORY,
    WRIST_VELOCITY,
    CaptureRequest,
    DispenseRequest,
    DispenseStop,
    DrainRequest,
    FrameHeader,
    GripperCommand,
    HotplateSetpoint,
    JointTrajectory,
    PathVelocity,
    PosesRequest,
    ResetRequest,
    StopArm,
    SuctionCommand,
    ToolCommand,
    ToolState,
    WristVelocity,
)
from services.runtime import ServiceContext, ServiceError, run_service
from services.runtime.bus import Bus, new_request_id
from services.runtime.log import current_request_id
from services.runtime.service import on_signals
from services.runtime.watch import AliveWatch
from services.sim.base import SimError
from services.sim.config import ENVIRONMENT, SimConfig
from services.sim.lab import Lab
from services.sim.loop import SimLoop

T = TypeVar("T")
RESET_TIMEOUT_S = 120.0
"""A random scene is redrawn until every tag is visible: up to max_draws renders."""
CALL_TIMEOUT_S = 30.0
FRAME_ENCODING = "image/raw;rgb8"
_CODES = set(get_args(ErrorCode))


def to_error(exc: SimError) -> Error:
    """The typed Error of a refused command (an unknown code becomes ``internal``: a bug to fix)."""
    code = exc.code if exc.code in _CODES else "internal"
    return Error(code=cast(ErrorCode, code), message=exc.message, object_id=exc.object_id, service="sim")


class BusSink:
    """The loop's sink on the bus: publishers declared once, camera frames as raw rgb8 bytes."""

    def __init__(self, bus: Bus, routes: tuple[Route, ...]) -> None:
        self.bus = bus
        self._pubs = {r.rel: bus.publisher(r) for r in routes}

    def put(self, route: Route, msg: Message, request_id: str = "") -> None:
        self._pubs[route.rel].put(msg, request_id=request_id)

    def put_frame(self, route: Route, header: FrameHeader, data: bytes) -> None:
        self._pubs[route.rel].put_binary(header, data, encoding=FRAME_ENCODING)

    def report(self, error: Error) -> None:
        self.bus.report_error(error)


def _goal_id() -> str:
    rid = current_request_id()
    return new_request_id() if rid in ("", "-") else rid


class SimService:
    """Binds each route to work on the sim thread."""

    def __init__(self, loop: SimLoop) -> None:
        self.loop = loop

    def run(self, fn: Callable[[Lab], T], timeout_s: float = CALL_TIMEOUT_S) -> T:
        try:
            return self.loop.call(fn, timeout_s)
        except SimError as exc:
            raise ServiceError(to_error(exc)) from None

    def _tool(self, change: Callable[[Lab], object]) -> ToolState:
        return self.run(lambda _: self.loop.do_tool(change))

    def serve(self, bus: Bus) -> None:
        loop = self.loop
        handlers: dict[Route, Callable[[Any], Message]] = {
            RESET: lambda r: self.run(lambda _: loop.do_reset(cast(ResetRequest, r).seed), RESET_TIMEOUT_S),
            TRAJECTORY: self.trajectory,
            STOP: lambda r: self.run(lambda _: loop.do_stop(cast(StopArm, r).reason)),
            GRIPPER: lambda r: self._tool(lambda lab: lab.gripper(cast(GripperCommand, r).action)),
            SUCTION: lambda r: self._tool(lambda lab: lab.suction(cast(SuctionCommand, r).on)),
            TOOL_CHANGE: lambda r: self._tool(lambda lab: lab.tool(cast(ToolCommand, r).action, r.tool)),
            HOTPLATE: self.hotplate,
            POSES: lambda r: self.run(lambda lab: lab.poses(cast(PosesRequest, r).objects)),
            CAPTURE: lambda r: self.run(lambda _: loop.do_capture(cast(CaptureRequest, r).cameras)),
            DISPENSE: self.dispense,
            DISPENSE_STOP: lambda r: self.run(lambda _: loop.do_dispense_stop(cast(DispenseStop, r).reason)),
            DRAIN: self.drain,
            MANIFEST: lambda r: self.run(lambda lab: lab.manifest()),
        }
        for route, handler in handlers.items():
            bus.serve(route, handler)
        bus.subscribe(WRIST_VELOCITY, lambda m: self.wrist(bus, m))
        bus.subscribe(PATH_VELOCITY, lambda m: self.path(bus, m))

    def trajectory(self, req: JointTrajectory) -> Message:
        goal = _goal_id()
        return self.run(lambda _: self.loop.do_trajectory(goal, req))

    def dispense(self, req: DispenseRequest) -> Message:
        goal = _goal_id()
        return self.run(lambda _: self.loop.do_dispense(goal, req))

    def hotplate(self, req: HotplateSetpoint) -> Message:
        def job(lab: Lab) -> Message:
            lab.set_hotplate(req.temp_c, req.stir_rpm)
            return lab.hotplate_raw()
        return self.run(job)

    def drain(self, req: DrainRequest) -> Message:
        return self.run(lambda lab: lab.drain(req.vessel, req.solvent, req.rinse_ml))

    def wrist(self, bus: Bus, cmd: WristVelocity) -> None:
        try:
            self.loop.call(lambda lab: lab.wrist_velocity(cmd), CALL_TIMEOUT_S)
        except SimError as exc:
            bus.report_error(to_error(exc))

    def path(self, bus: Bus, cmd: PathVelocity) -> None:
        try:
            self.loop.call(lambda lab: lab.path_velocity(cmd), CALL_TIMEOUT_S)
        except SimError as exc:
            bus.report_error(to_error(exc))


COMMANDER = "skills"
"""The one service that moves the arm and runs the devices (the access control lets no other)."""


def _commander_lost(ctx: ServiceContext, loop: SimLoop, name: str) -> None:
    """The skills went away (died, hung for a lease, or the router went): stop the arm, the pump and
    the hotplate, so that nothing goes on moving or heating with nobody in command. On a thread of its
    own: this is called on Zenoh's."""
    if name != COMMANDER:
        return

    def stop() -> None:
        reason = f"the {COMMANDER} service went away"

        def everything(lab: Lab) -> None:
            loop.do_stop(reason)
            loop.do_dispense_stop(reason)
            lab.set_hotplate(None, 0.0)
        try:
            loop.call(everything, CALL_TIMEOUT_S)
            ctx.log.warning("%s: the arm, the pump and the hotplate are stopped", reason)
        except SimError as exc:
            ctx.log.error("%s, and stopping failed: %s", reason, exc.message)
    threading.Thread(target=stop, name="commander-lost", daemon=True).start()


def setup(ctx: ServiceContext, started: list[SimLoop] | None = None) -> Callable[[ServiceContext], None]:
    """Parse the config, build the lab on its thread, serve its routes. Raises ConfigError."""
    cfg = SimConfig.from_env(ctx.env)
    sink = BusSink(ctx.bus, tuple(r for r in ROUTES if r.kind in ("state", "event")))
    loop = SimLoop(Lab, sink, cfg)
    if started is not None:
        started.append(loop)

    def on_signal() -> None:
        # The sim thread must be out of every publisher before the shell closes the bus (an undeclare
        # racing a put aborts the process), so it stops first; then the shell's own stop.
        loop.join(10.0)
        ctx.stop.set()

    on_signals(on_signal)
    loop.start()
    if ctx.stop.is_set():  # a signal that came before the handler above
        loop.join(10.0)
    SimService(loop).serve(ctx.bus)
    AliveWatch(ctx.bus).on_lost(lambda name: _commander_lost(ctx, loop, name))
    ctx.log.info("sim ready: rtf=%s seed=%s camera_hz=%g calibration=%s",
                 "max" if cfg.rtf is None else f"{cfg.rtf:g}", cfg.seed, cfg.camera_hz, cfg.calibration)

    def tick(c: ServiceContext) -> None:
        if loop.failed is not None:
            c.status = "degraded"

    return tick


def main() -> int:
    loops: list[SimLoop] = []
    rc = run_service("sim", lambda ctx: setup(ctx, loops), summary="the MuJoCo lab: the arm, the scale, the hotplate "
                     "and two cameras, on the bus", variables=ENVIRONMENT)
    for loop in loops:  # the sim thread closes its renderer itself; wait for it
        loop.join(10.0)
    return rc

