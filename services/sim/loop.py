"""The sim thread: the one thread that owns the ``Lab`` (it is not thread-safe).

It steps the lab in fixed chunks of ``CHUNK_STEPS`` physics steps (20 ms of sim time), publishes
each stream when its sim-time period is due, and runs commands that other threads hand it
(``call``) between chunks. Stepping never looks at the wall clock, so a seed and the sequence of
commands (and the chunk each lands in) fix the run; only the pacing sleeps depend on the wall
clock and the real-time factor. With ``rtf=None`` it runs as fast as it can.

Goals (trajectory, dispense) follow the action pattern: the command that starts one replies
``Accepted`` with the caller's request id as ``goal_id``; when the lab reports the goal ended
(finished, stopped, cut short by a reset) the loop publishes exactly one done event with that id.
"""

from __future__ import annotations

import collections
import logging
import pathlib
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import msgspec

from schemas.base import Accepted, Error, Message
from schemas.keys import Route
from schemas.sim import (
    CAMERAS,
    CLOCK,
    CONTENTS,
    DISPENSE_DONE,
    HOTPLATE_RAW,
    JOINTS,
    SCALE_RAW,
    TOOL,
    TRAJECTORY_DONE,
    ArmStopped,
    CaptureReply,
    DispenseRequest,
    DispenseStopped,
    FrameHeader,
    JointTrajectory,
    ResetReply,
    ToolState,
)
from services.sim import cameras
from services.sim.base import SimError
from services.sim.config import SimConfig
from services.sim.lab import Lab, check_seed
from services.sim.placement import ScenePlan
from services.sim.scene import TIMESTEP_S

T = TypeVar("T")
log = logging.getLogger("autochem.sim")

CHUNK_STEPS = 10
"""20 ms of sim time: the period of the fastest streams (clock, joints, scale at 50 Hz)."""
RATES_HZ: dict[str, float] = {"clock": 50.0, "joints": 50.0, "scale": 50.0, "hotplate": 10.0, "contents": 2.0}
TOOL_MAX_GAP_S = 0.2
"""Tool state goes out on every change and at least every 0.2 s (5 Hz)."""
MAX_LAG_S = 0.25
"""Further behind the wall clock than this, pacing starts afresh instead of sprinting to catch up."""
RTF_WINDOW_S = 1.0


class Sink(Protocol):
    """Where the loop's messages go: the bus in the service, a list in tests."""

    def put(self, route: Route, msg: Message, request_id: str = "") -> None: ...

    def put_frame(self, route: Route, header: FrameHeader, data: bytes) -> None: ...

    def report(self, error: Error) -> None: ...


@dataclass
class _Job:
    fn: Callable[[], Any]
    done: threading.Event = field(default_factory=threading.Event)
    result: Any = None
    error: BaseException | None = None


def write_calibration_if_changed(lab: Lab, path: pathlib.Path) -> bool:
    """Write the calibration file (atomically) unless it already holds exactly this; True if written."""
    with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".calib-", suffix=".json", delete=False) as f:
        tmp = pathlib.Path(f.name)
    try:
        cameras.write_calibration(tmp, lab.calibration())
        if path.exists() and path.read_bytes() == tmp.read_bytes():
            return False
        tmp.replace(path)
        return True
    finally:
        tmp.unlink(missing_ok=True)


class SimLoop:
    """Owns a ``Lab`` on its own thread. ``start`` builds the lab there; ``call`` runs work on it."""

    def __init__(self, make_lab: Callable[[], Lab], sink: Sink, cfg: SimConfig,
                 stop: threading.Event | None = None, wall: Callable[[], float] = time.monotonic) -> None:
        self._make_lab = make_lab
        self.sink = sink
        self.cfg = cfg
        self.stop_event = stop or threading.Event()
        self._wall = wall
        self._jobs: collections.deque[_Job] = collections.deque()
        self._wake = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._start_error: BaseException | None = None
        self.failed: str | None = None
        self.lab: Lab
        self.traj_goal: str | None = None
        self.dose_goal: str | None = None
        self._periods = {k: max(1, round(1.0 / (hz * TIMESTEP_S))) for k, hz in RATES_HZ.items()}
        if cfg.camera_hz > 0:
            self._periods["cameras"] = max(1, round(1.0 / (cfg.camera_hz * TIMESTEP_S)))
        self._due: dict[str, int] = {}
        self._tool_key: tuple[object, ...] | None = None
        self._tool_sent_s = -1.0
        self._rtf_marks: collections.deque[tuple[float, float]] = collections.deque()

    # -- lifecycle (any thread) ----------------------------------------------------------------

    def start(self, timeout_s: float = 300.0) -> None:
        """Start the thread and wait until the lab is built, reset and calibrated. Re-raises its error."""
        self._thread = threading.Thread(target=self._run, name="sim", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"the sim lab was not ready within {timeout_s:g} s")
        if self._start_error is not None:
            raise self._start_error

    def join(self, timeout_s: float = 10.0) -> None:
        self.stop_event.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def call(self, fn: Callable[[Lab], T], timeout_s: float = 60.0) -> T:
        """Run ``fn(lab)`` on the sim thread between two chunks and return its result (or raise its error).

        Raises SimError("unavailable") when the loop has stopped, "timeout" when it did not get to it."""
        if self.failed is not None or self.stop_event.is_set():
            raise SimError("unavailable", f"the sim loop is not running ({self.failed or 'stopping'})")
        job = _Job(lambda: fn(self.lab))
        self._jobs.append(job)
        self._wake.set()
        deadline = time.monotonic() + timeout_s
        while not job.done.wait(min(0.5, max(deadline - time.monotonic(), 0.0))):
            if self._thread is not None and not self._thread.is_alive():
                raise SimError("unavailable", f"the sim loop has stopped ({self.failed or 'stopping'})")
            if time.monotonic() >= deadline:
                raise SimError("timeout", f"the sim thread did not run the command within {timeout_s:g} s")
        if job.error is not None:
            raise job.error
        return job.result

    # -- the thread ----------------------------------------------------------------------------

    def build(self) -> None:
        """Build the lab on the calling thread, reset it to the configured scene, write the calibration.
        ``start`` does this on the sim thread; a test that drives ``tick`` itself calls it directly."""
        self.lab = self._make_lab()
        if self.cfg.seed is not None:
            self.lab.reset(self.cfg.seed)
        if write_calibration_if_changed(self.lab, self.cfg.calibration):
            log.info("wrote the camera calibration to %s", self.cfg.calibration)

    def _run(self) -> None:
        try:
            self.build()
        except BaseException as exc:  # the service's setup re-raises it
            self._start_error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            self._loop()
        except Exception as exc:
            if not self.stop_event.is_set():  # a closing bus during shutdown is not a failure
                log.exception("the sim loop failed")
                self.failed = f"{type(exc).__name__}: {exc}"
        finally:
            self._fail_pending()
            self.lab.close()

    def _loop(self) -> None:
        anchor = (self._wall(), self.lab.d.time)
        while not self.stop_event.is_set():
            t_before = self.lab.d.time
            self._run_jobs()
            if self.lab.d.time != t_before:  # a reset moved sim time: pace from here
                anchor = (self._wall(), self.lab.d.time)
            if self.cfg.rtf is not None:
                ahead = anchor[0] + (self.lab.d.time - anchor[1]) / self.cfg.rtf - self._wall()
                if ahead > 0:
                    self._wake.wait(ahead)
                    self._wake.clear()
                    continue
                if ahead < -MAX_LAG_S:
                    anchor = (self._wall(), self.lab.d.time)
            self.tick()

    def _run_jobs(self) -> None:
        while self._jobs:
            job = self._jobs.popleft()
            try:
                job.result = job.fn()
            except BaseException as exc:  # handed back to the caller's thread
                job.error = exc
            job.done.set()
            self._check_goals()

    def _fail_pending(self) -> None:
        while self._jobs:
            job = self._jobs.popleft()
            job.error = SimError("unavailable", "the sim is stopping")
            job.done.set()

    def tick(self) -> None:
        """Advance one chunk and publish what is due (on the sim thread, or a test's own thread)."""
        lab = self.lab
        try:
            lab.step(CHUNK_STEPS)
        except SimError as exc:
            # MuJoCo has already reset its data; put the lab back into its scene and say so loudly.
            log.error("%s; resetting to the scene of seed %s", exc.message, lab.seed)
            self.sink.report(Error(code="internal", message=f"{exc.message}; the lab was reset to its scene "
                                   f"(seed {lab.seed}) and running goals ended", service="sim"))
            self.end_goals("physics diverged")
            lab.reset(lab.seed)
            self._restart_streams()
        self.publish_due()
        self._check_goals()

    def _restart_streams(self) -> None:
        self._due.clear()
        self._tool_key = None
        self._rtf_marks.clear()

    def publish_due(self) -> None:
        lab, sink = self.lab, self.sink
        step = lab.steps
        now = self._wall()
        self._rtf_marks.append((now, lab.d.time))
        while len(self._rtf_marks) > 2 and now - self._rtf_marks[0][0] > RTF_WINDOW_S:
            self._rtf_marks.popleft()
        # Each stream goes out at the multiples of its period in sim time (t = period, 2 period, ...).
        due = [k for k, p in self._periods.items() if step >= self._due.get(k, p)]
        for k in due:
            self._due[k] = (step // self._periods[k] + 1) * self._periods[k]
        if "clock" in due:
            sink.put(CLOCK, msgspec.structs.replace(lab.clock(), real_time_factor=self.real_time_factor()))
        if "joints" in due:
            sink.put(JOINTS, lab.joint_states())
        if "scale" in due:
            sink.put(SCALE_RAW, lab.scale_raw())
        if "hotplate" in due:
            sink.put(HOTPLATE_RAW, lab.hotplate_raw())
        if "contents" in due:
            sink.put(CONTENTS, lab.contents())
        self.publish_tool()
        if "cameras" in due:
            self.publish_frames(lab.scene.cameras)

    def real_time_factor(self) -> float:
        """Sim seconds per wall second over the last ``RTF_WINDOW_S`` (0 before two chunks)."""
        if len(self._rtf_marks) < 2:
            return 0.0
        (w0, s0), (w1, s1) = self._rtf_marks[0], self._rtf_marks[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0

    def publish_tool(self, force: bool = False) -> None:
        lab = self.lab
        key = (lab.mounted, lab.closed, lab.suction_on, lab.held)
        if force or key != self._tool_key or lab.d.time - self._tool_sent_s >= TOOL_MAX_GAP_S - 1e-9:
            self.sink.put(TOOL, lab.tool_state())
            self._tool_key, self._tool_sent_s = key, lab.d.time

    def publish_frames(self, cams: tuple[str, ...]) -> tuple[FrameHeader, ...]:
        headers = []
        for cam in cams:
            header, data = self.lab.frame(cam)
            self.sink.put_frame(CAMERAS[cam], header, data)
            headers.append(header)
        return tuple(headers)

    def _check_goals(self) -> None:
        lab = self.lab
        if self.traj_goal is not None and (tr := lab.trajectory_result()) is not None:
            goal, self.traj_goal = self.traj_goal, None
            self.sink.put(TRAJECTORY_DONE, msgspec.structs.replace(tr, goal_id=goal), request_id=goal)
        if self.dose_goal is not None and (dr := lab.dispense_result()) is not None:
            goal, self.dose_goal = self.dose_goal, None
            self.sink.put(DISPENSE_DONE, msgspec.structs.replace(dr, goal_id=goal), request_id=goal)

    def end_goals(self, why: str) -> None:
        """End running goals now (their done events go out), e.g. before a reset."""
        self.lab.stop_arm(f"cut short: {why}")
        self.lab.dispense_stop(f"cut short: {why}")
        self._check_goals()

    # -- commands: run on the sim thread through ``call`` --------------------------------------

    def do_reset(self, seed: int | None) -> ResetReply:
        check_seed(seed)  # before the running goals end: a refused reset changes nothing
        self.end_goals("reset")
        reply = self.lab.reset(seed)
        self._restart_streams()
        self.publish_tool(force=True)
        return reply

    def do_set_scene(self, plan: ScenePlan) -> ResetReply:
        """Reset to a given scene plan (``Lab.set_scene``), as ``do_reset`` does to a seed's."""
        self.end_goals("reset")
        reply = self.lab.set_scene(plan)
        self._restart_streams()
        self.publish_tool(force=True)
        return reply

    def do_tool(self, change: Callable[[Lab], object]) -> ToolState:
        """A gripper, suction or tool-change command: ``change(lab)``, then the tool state, published
        at once (not at its next period) and returned."""
        change(self.lab)
        self.publish_tool(force=True)
        return self.lab.tool_state()

    def do_trajectory(self, goal_id: str, traj: JointTrajectory) -> Accepted:
        if self.traj_goal is not None:
            raise SimError("invalid_request", f"trajectory: busy with goal {self.traj_goal}; stop it or wait")
        self.lab.execute_trajectory(traj)
        self.traj_goal = goal_id
        return Accepted(goal_id=goal_id, skill="trajectory")

    def do_stop(self, reason: str) -> ArmStopped:
        goal = self.traj_goal
        ended = self.lab.stop_arm(f"stopped: {reason}" if reason else "stopped")
        self._check_goals()
        return ArmStopped(header=self.lab.header(), stopped_goal=goal if ended is not None else None,
                          position_rad=self.lab.joint_states().position_rad)

    def do_dispense(self, goal_id: str, req: DispenseRequest) -> Accepted:
        if self.dose_goal is not None:
            raise SimError("invalid_request", f"dispense: busy with goal {self.dose_goal}; stop it or wait")
        self.lab.dispense_start(req.vessel, req.reagent, req.volume_ml, req.flow_ml_s)
        self.dose_goal = goal_id
        return Accepted(goal_id=goal_id, skill="dispense")

    def do_dispense_stop(self, reason: str) -> DispenseStopped:
        goal = self.dose_goal
        ended = self.lab.dispense_stop(f"stopped: {reason}" if reason else "stopped")
        self._check_goals()
        return DispenseStopped(header=self.lab.header(), stopped_goal=goal if ended is not None else None,
                               dispensed_ml=ended.dispensed_ml if ended is not None else 0.0)

    def do_capture(self, cams: tuple[str, ...]) -> CaptureReply:
        known = self.lab.scene.cameras
        unknown = [c for c in cams if c not in known]
        if unknown:
            raise SimError("invalid_request", f"capture: unknown camera {unknown[0]!r}; cameras: {', '.join(known)}")
        return CaptureReply(header=self.lab.header(), frames=self.publish_frames(cams or known))
