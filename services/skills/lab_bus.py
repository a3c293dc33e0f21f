"""The skills' ports bound to the bus: the sim's arm and devices, perception's streams, the planner.

Telemetry (clock, joints, tool, hotplate, filtered scale and temperature) is kept as the latest
message of each stream; commands are rpcs; the sim's trajectories and dispenses are actions.
``sleep_s`` waits on the sim's clock, so control loops run on sim time at any real-time factor.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from schemas import perception, planner, sim
from schemas.base import Message
from schemas.keys import Route
from schemas.perception import ScaleReading, TemperatureReading, WorldState
from schemas.planner import Goal, PlanReply, PlanRequest
from schemas.sim import HotplateRaw, JointTrajectory, ToolState, TrajectoryResult
from services.runtime.action import ActionClient
from services.runtime.bus import Bus, RpcError
from services.runtime.watch import AliveWatch
from services.skills.ports import PUMP_OVERASK, Joints, SkillError, fail

STREAM_TIMEOUT_S = 10.0  # wall time to wait for a stream's first message (or for sim time to pass)


@dataclass(frozen=True)
class LabBusConfig:
    """Wall times in s. plan_timeout_s: for one planner call: twice the default ``time_budget_s``
    (60 s) of the request it sends, so that the planner's own timeout reply arrives first;
    trajectory_margin_s: beyond a trajectory's own duration (divided by the real-time factor the
    sim reports); call_timeout_s: for every other rpc (the world state's has its own 30 s)."""

    plan_timeout_s: float = 120.0
    trajectory_margin_s: float = 30.0
    call_timeout_s: float = 10.0


class _Latest:
    """The newest message of one stream, with a condition to wait for the next one."""

    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.msg: Any = None
        self.count = 0

    def put(self, msg: Any) -> None:
        with self.cv:
            self.msg = msg
            self.count += 1
            self.cv.notify_all()

    def get(self, what: str) -> Any:
        with self.cv:
            if self.msg is None and not self.cv.wait_for(lambda: self.msg is not None, STREAM_TIMEOUT_S):
                raise fail("unavailable", f"no {what} received within {STREAM_TIMEOUT_S:g} s (is it running?)")
            return self.msg


class LabBus:
    """Implements ``Clock``, ``Arm``, ``Devices``, ``Sensors`` and ``Motion`` over one bus."""

    def __init__(self, bus: Bus, cfg: LabBusConfig = LabBusConfig(), watch: AliveWatch | None = None) -> None:
        self.bus, self.cfg = bus, cfg
        self.stopped = threading.Event()  # set by a stop: every wait in a running skill ends at once
        self._clock, self._joints, self._tool = _Latest(), _Latest(), _Latest()
        self._hotplate, self._scale, self._temp = _Latest(), _Latest(), _Latest()
        for route, box in ((sim.CLOCK, self._clock), (sim.JOINTS, self._joints), (sim.TOOL, self._tool),
                           (sim.HOTPLATE_RAW, self._hotplate), (perception.SCALE, self._scale),
                           (perception.TEMPERATURE, self._temp)):
            bus.subscribe(route, box.put)
        self._trajectories = ActionClient(bus, sim.TRAJECTORY_DONE, watch)  # ends at once if the sim goes
        self._path = bus.publisher(sim.PATH_VELOCITY)

    def _call(self, route: Route, req: Message, timeout_s: float | None = None) -> Any:
        try:
            return self.bus.call(route, req, timeout_s=timeout_s or self.cfg.call_timeout_s)
        except RpcError as exc:
            raise SkillError(exc.error) from None

    # Clock
    def now_s(self) -> float:
        return float(self._clock.get("sim clock").sim_time_ns) * 1e-9

    def sleep_s(self, sim_seconds: float) -> None:
        if self.stopped.is_set():
            raise fail("cancelled", "stopped")
        end = self.now_s() + sim_seconds
        c = self._clock
        with c.cv:
            ok = c.cv.wait_for(lambda: self.stopped.is_set() or c.msg.sim_time_ns * 1e-9 >= end,
                               STREAM_TIMEOUT_S + sim_seconds * 10)
        if self.stopped.is_set():
            raise fail("cancelled", "stopped")
        if not ok:
            raise fail("unavailable", "sim time stopped advancing (is the sim running?)")

    # Arm
    def run(self, trajectory: JointTrajectory) -> TrajectoryResult:
        if self.stopped.is_set():
            raise fail("cancelled", "stopped")
        rtf = max(float(self._clock.get("sim clock").real_time_factor), 0.05)
        timeout = trajectory.t_s[-1] / rtf + self.cfg.trajectory_margin_s
        try:
            res: TrajectoryResult = self._trajectories.run(sim.TRAJECTORY, trajectory, timeout_s=timeout)
        except RpcError as exc:
            raise SkillError(exc.error) from None
        if self.stopped.is_set():
            raise fail("cancelled", "stopped during a trajectory")
        return res

    def path_rate(self, path: Sequence[Joints], rate_per_s: float, duration_s: float) -> None:
        self._path.put(sim.PathVelocity(path_rad=tuple(path), rate_per_s=rate_per_s, duration_s=duration_s))

    def stop(self) -> None:
        self._call(sim.STOP, sim.StopArm(reason="skills stop"))

    def joints(self) -> Joints:
        return tuple(self._joints.get("joint states").position_rad)

    def tool_state(self) -> ToolState:
        st: ToolState = self._tool.get("tool state")
        return st

    def grip(self, close: bool) -> ToolState:
        st: ToolState = self._call(sim.GRIPPER, sim.GripperCommand(action="close" if close else "open"))
        return st

    def suction(self, on: bool) -> ToolState:
        st: ToolState = self._call(sim.SUCTION, sim.SuctionCommand(on=on))
        return st

    def couple(self, tool: str) -> ToolState:
        st: ToolState = self._call(sim.TOOL_CHANGE, sim.ToolCommand(action="couple", tool=tool))  # type: ignore[arg-type]
        return st

    def release(self, tool: str) -> ToolState:
        st: ToolState = self._call(sim.TOOL_CHANGE, sim.ToolCommand(action="release", tool=tool))  # type: ignore[arg-type]
        return st

    # Devices
    def hotplate(self, temp_c: float | None, rpm: float) -> None:
        self._call(sim.HOTPLATE, sim.HotplateSetpoint(temp_c=temp_c, stir_rpm=rpm))

    def hotplate_state(self) -> HotplateRaw:
        st: HotplateRaw = self._hotplate.get("hotplate telemetry")
        return st

    def dispense(self, vessel: str, reagent: str, volume_ml: float) -> None:
        self._call(sim.DISPENSE, sim.DispenseRequest(vessel=vessel, reagent=reagent, volume_ml=volume_ml * PUMP_OVERASK))

    def stop_dispense(self) -> None:
        self._call(sim.DISPENSE_STOP, sim.DispenseStop(reason="mass reached"))

    def drain(self, vessel: str) -> None:
        self._call(sim.DRAIN, sim.DrainRequest(vessel=vessel))

    # Sensors
    def scale(self) -> ScaleReading:
        r: ScaleReading = self._scale.get("filtered scale stream (perception)")
        return r

    def temperature(self) -> TemperatureReading:
        r: TemperatureReading = self._temp.get("filtered temperature stream (perception)")
        return r

    # Motion
    def ground(self) -> WorldState:
        req = perception.WorldStateRequest(mounted_tool=self.tool_state().mounted)
        world: WorldState = self._call(perception.WORLD_STATE, req, timeout_s=30.0)
        if world.errors:
            raise SkillError(world.errors[0])
        return world

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints) -> PlanReply:
        req = PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=q_start)
        reply: PlanReply = self._call(planner.PLAN, req, timeout_s=self.cfg.plan_timeout_s)
        return reply

