"""The skills' ports over an in-process sim that is stepped on the caller's thread: no bus, no pacing.

    lab = SteppedLab(calibration=tmp / "calib.json", plan=scene_plan)   # builds the lab, sets it out
    change_tool(lab, lab, "two_finger")          # every skill runs over it as over ``LabBus``
    lab.sim.contents()                           # the sim's ground truth, for a benchmark's checks

The parts are the running system's, called directly: the sim's loop (``SimLoop.tick``: one chunk of
20 ms of sim time, then the streams that are due), perception's filters (``SensorStreams``) and its
core (``PerceptionCore``, on frames the sim renders on request), and the planner. Sim time passes
only while a skill waits (``sleep_s``, ``run``), so a control loop sees every sample whatever the
machine's speed, and a run goes as fast as the physics steps. ``Watch`` keeps the ground truth a
benchmark checks: the worst tilt of a vessel carried by a trajectory, and the seconds each vessel
was stirred on the plate.
"""

from __future__ import annotations

import math
import pathlib
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

from models import load_labware
from schemas import sim
from schemas.base import Error, Message
from schemas.keys import Route
from schemas.perception import ScaleReading, TemperatureReading, WorldState, WorldStateRequest
from schemas.planner import Goal, PlanReply, PlanRequest
from schemas.sim import FrameHeader, HotplateRaw, JointTrajectory, ToolState, TrajectoryResult
from services.perception.pipeline import PerceptionCore
from services.perception.service import PerceptionServiceConfig, decode_frame
from services.perception.streams import SensorStreams
from services.planner.planner import plan as plan_motion
from services.sim.base import SimError
from services.sim.config import SimConfig
from services.sim.lab import Lab
from services.sim.loop import SimLoop
from services.sim.placement import ScenePlan
from services.sim.service import to_error
from services.skills.ports import PUMP_OVERASK, Joints, SkillError, fail

T = TypeVar("T")
TRAJECTORY_MARGIN_S = 30.0
"""Sim seconds a trajectory may run beyond its own duration before it counts as hung."""
STREAM_WAIT_S = 2.0
"""Sim seconds to wait for a stream's first message."""


def _sim(fn: Callable[[], T]) -> T:
    try:
        return fn()
    except SimError as exc:
        raise SkillError(to_error(exc)) from None


@dataclass
class Watch:
    """Ground truth sampled at every chunk: ``max_carry_tilt_deg`` (the worst tilt of a held vessel
    while a trajectory ran: carries, never the pour, which tilts by path rate), ``worst`` (where),
    ``stirred_s`` (sim seconds each vessel sat on the plate with the bar turning in it),
    ``trajectories`` (how many were started)."""

    trajectories: int = 0
    max_carry_tilt_deg: float = 0.0
    worst: str = ""
    stirred_s: dict[str, float] = field(default_factory=dict)


class SteppedLab:
    """Implements ``Clock``, ``Arm``, ``Devices``, ``Sensors`` and ``Motion``, and is the loop's ``Sink``.

    ``calibration``: where the sim writes its camera calibration and perception reads it;
    ``plan``: the scene to set out (None: the sim's default scene); ``plan_budget_s``/``particles``:
    the planner's, for the rack moves this lab plans itself (0: the planner's defaults)."""

    def __init__(self, calibration: pathlib.Path, plan: ScenePlan | None = None, plan_budget_s: float = 60.0,
                 particles: int = 0) -> None:
        self.streams = SensorStreams()
        self.plan_budget_s, self.particles = plan_budget_s, particles
        self.watch = Watch()
        self.sim_errors: list[Error] = []
        self._latest: dict[str, Message] = {}
        self._scale: ScaleReading | None = None
        self._temp: TemperatureReading | None = None
        self._done: dict[str, Message] = {}
        self._frames: dict[str, tuple[FrameHeader, bytes]] = {}
        self._in_trajectory = False
        lw = load_labware()
        self._vessels = {o for o in lw.instances if lw.kinds[lw.kind_of(o)].capacity_ml > 0}
        self.loop = SimLoop(Lab, self, SimConfig(rtf=None, seed=None, camera_hz=0.0, calibration=calibration))
        self.loop.build()  # the default scene, and the calibration file perception reads next
        if plan is not None:
            self.loop.do_set_scene(plan)
        self.sim: Lab = self.loop.lab
        self._t_last = self.sim.d.time
        pcfg = PerceptionServiceConfig(calibration_path=calibration)
        self.perception = PerceptionCore(pcfg.load_calibration(), pcfg.core_config())
        self._tick()

    def close(self) -> None:
        self.sim.close()

    # Sink
    def put(self, route: Route, msg: Message, request_id: str = "") -> None:
        if route == sim.SCALE_RAW:
            for r in self.streams.on_scale(msg):  # type: ignore[arg-type]
                self._scale = r
        elif route == sim.HOTPLATE_RAW:
            for t in self.streams.on_hotplate(msg):  # type: ignore[arg-type]
                self._temp = t
        if route in (sim.TRAJECTORY_DONE, sim.DISPENSE_DONE):
            self._done[request_id] = msg
        else:
            self._latest[route.rel] = msg

    def put_frame(self, route: Route, header: FrameHeader, data: bytes) -> None:
        self._frames[header.camera] = (header, data)

    def report(self, error: Error) -> None:
        self.sim_errors.append(error)

    def _get(self, route: Route) -> Message:
        msg = self._latest.get(route.rel)
        if msg is None:
            raise fail("unavailable", f"no {route.rel} from the sim")
        return msg

    # Clock
    def now_s(self) -> float:
        return float(self.sim.d.time)

    def sleep_s(self, sim_seconds: float) -> None:
        """Step until ``sim_seconds`` have passed: whole chunks, at least one (as a wait on the bus
        lasts until the next clock message), so a loop sleeping a rounding error still advances."""
        end = self.now_s() + sim_seconds
        self._tick()
        while self.now_s() < end - 1e-9:
            self._tick()

    def _tick(self) -> None:
        self.loop.tick()
        lab, w = self.sim, self.watch
        dt, self._t_last = lab.d.time - self._t_last, lab.d.time
        if lab.stirring() and (v := lab.vessel_on_plate()) is not None:
            w.stirred_s[v] = w.stirred_s.get(v, 0.0) + dt
        held = lab.held
        if self._in_trajectory and held in self._vessels:
            qw, qx, qy, qz = lab.d.xquat[lab.m.body(held).id]
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))))
            if tilt > w.max_carry_tilt_deg:
                w.max_carry_tilt_deg = tilt
                w.worst = f"{held} tilted {tilt:.2f} deg at sim time {lab.d.time:.2f} s"

    # Arm
    def run(self, trajectory: JointTrajectory) -> TrajectoryResult:
        goal = uuid.uuid4().hex
        _sim(lambda: self.loop.do_trajectory(goal, trajectory))
        self.watch.trajectories += 1
        deadline = self.now_s() + trajectory.t_s[-1] + TRAJECTORY_MARGIN_S
        self._in_trajectory = True
        try:
            while goal not in self._done:
                if self.now_s() > deadline:
                    self.stop()
                    raise fail("timeout", f"a {trajectory.t_s[-1]:.1f} s trajectory had not ended after "
                               f"{TRAJECTORY_MARGIN_S:g} s more")
                self._tick()
        finally:
            self._in_trajectory = False
        res = self._done.pop(goal)
        assert isinstance(res, TrajectoryResult)
        return res

    def path_rate(self, path: Sequence[Joints], rate_per_s: float, duration_s: float) -> None:
        cmd = sim.PathVelocity(path_rad=tuple(path), rate_per_s=rate_per_s, duration_s=duration_s)
        _sim(lambda: self.sim.path_velocity(cmd))

    def stop(self) -> None:
        _sim(lambda: self.loop.do_stop("skills stop"))

    def joints(self) -> Joints:
        return tuple(self._get(sim.JOINTS).position_rad)  # type: ignore[attr-defined]

    def tool_state(self) -> ToolState:
        st = self._get(sim.TOOL)
        assert isinstance(st, ToolState)
        return st

    def _tool(self, change: Callable[[Lab], object]) -> ToolState:
        return _sim(lambda: self.loop.do_tool(change))

    def grip(self, close: bool) -> ToolState:
        return self._tool(lambda lab: lab.gripper("close" if close else "open"))

    def suction(self, on: bool) -> ToolState:
        return self._tool(lambda lab: lab.suction(on))

    def couple(self, tool: str) -> ToolState:
        return self._tool(lambda lab: lab.tool("couple", tool))

    def release(self, tool: str) -> ToolState:
        return self._tool(lambda lab: lab.tool("release", tool))

    # Devices
    def hotplate(self, temp_c: float | None, rpm: float) -> None:
        _sim(lambda: self.sim.set_hotplate(temp_c, rpm))

    def hotplate_state(self) -> HotplateRaw:
        st = self._get(sim.HOTPLATE_RAW)
        assert isinstance(st, HotplateRaw)
        return st

    def dispense(self, vessel: str, reagent: str, volume_ml: float) -> None:
        req = sim.DispenseRequest(vessel=vessel, reagent=reagent, volume_ml=volume_ml * PUMP_OVERASK)
        _sim(lambda: self.loop.do_dispense(uuid.uuid4().hex, req))

    def stop_dispense(self) -> None:
        _sim(lambda: self.loop.do_dispense_stop("mass reached"))

    def drain(self, vessel: str) -> None:
        _sim(lambda: self.sim.drain(vessel))

    # Sensors
    def _await(self, read: Callable[[], T | None], what: str) -> T:
        end = self.now_s() + STREAM_WAIT_S
        while (v := read()) is None:
            if self.now_s() > end:
                raise fail("unavailable", f"no {what} within {STREAM_WAIT_S:g} s of sim time")
            self._tick()
        return v

    def scale(self) -> ScaleReading:
        return self._await(lambda: self._scale, "filtered scale reading")

    def temperature(self) -> TemperatureReading:
        return self._await(lambda: self._temp, "filtered temperature reading")

    # Motion
    def world_state(self, request: WorldStateRequest) -> WorldState:
        """Perception's World State from a frame pair rendered now (as its rpc with capture on)."""
        self._frames.clear()
        _sim(lambda: self.loop.do_capture(()))
        frames = {}
        for cam, (header, data) in self._frames.items():
            intr = self.perception.calibration.camera(cam).intrinsics
            frames[cam] = decode_frame(cam, header, data, (intr.width_px, intr.height_px))
        stamp = max(h.header.stamp_ns for h, _ in self._frames.values())
        self.perception.observe(frames, stamp, color="rgb")
        return self.perception.ground(request, stamp)

    def ground(self) -> WorldState:
        world = self.world_state(WorldStateRequest(mounted_tool=self.tool_state().mounted))
        if world.errors:
            raise SkillError(world.errors[0])
        return world

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints) -> PlanReply:
        req = PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=q_start, particles=self.particles,
                          time_budget_s=self.plan_budget_s)
        r = plan_motion(req)
        if isinstance(r, Error):
            raise SkillError(r)
        return r
