"""Trajectory execution with monitoring, grasps and releases, and the closed-loop pour spliced
into a planned Transfer.

A plan runs as phases (``phases``): its points as monitored sim trajectories, cut where a segment
starts or stops holding an object (the gripper closes or opens there, or the vacuum switches, and
the sim's tool state must confirm it), and at the Pour segments: the arm runs to the first Pour
point (the vessel upright, its lip over the target's opening), then ``PourController`` tilts the
vessel about the lip, along the planned Pour segment, on the filtered scale weight until the
target mass is reached and brings it back upright, and the rest of the plan runs from there. A
run aborts with an Error when the tracking error exceeds ``TRACKING_LIMIT_RAD`` or the sim
reports a contact the plan did not expect.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from models import load_labware, load_reagents, load_tools
from models.paths import nearest_on_path
from models.vessels import interior_radius_m, onset_tilt_rad
from schemas.executive import PourOutcome
from schemas.planner import PlanReply, Segment, TrajectoryPoint
from schemas.sim import JointTrajectory, ToolState
from schemas.skills import PourSpec
from services.skills.ports import Arm, Clock, Joints, Sensors, fail
from services.skills.pouring import PourConfig, PourController

TRACKING_LIMIT_RAD = 0.08
"""Largest joint tracking error (rad) tolerated while a trajectory runs; the sim's position
loops track planned trajectories far closer than this, so exceeding it means a collision or a
stall, not noise."""
JOIN_TOL_RAD = 1e-3
POUR_OPERATOR = "Pour"
# Before the first degree of tilt the arm holds the pour's first point until within this of it: the
# motion there ends with the arm up to ~0.05 rad behind (the servos' lag at speed), and a pour
# begun at once tilted the vessel while its lip still travelled the last 13 mm to the target's
# opening (seen in the slow end-to-end test; a lip off the opening is where a pour spills).
POUR_START_TOL_RAD = 2e-3
POUR_SETTLE_S = 2.0


def trajectory(points: Sequence[TrajectoryPoint], q_now: Joints, allowed: tuple[str, ...] = ()) -> JointTrajectory:
    """Points as a sim trajectory starting at t = 0 from ``q_now`` (prepended when the first point
    is elsewhere, with the time the fastest joint needs at 1 rad/s). ``allowed``: objects the sim
    may see the tool touch on the way (the object just grasped or released)."""
    if not points:
        raise fail("invalid_request", "an empty trajectory")
    t0 = points[0].t_s
    ts = [p.t_s - t0 for p in points]
    qs = [tuple(p.q_rad) for p in points]
    gap = max(abs(a - b) for a, b in zip(q_now, qs[0], strict=True))
    if gap > JOIN_TOL_RAD:
        lead = max(gap / 1.0, 0.2)
        ts = [0.0] + [t + lead for t in ts]
        qs = [tuple(q_now), *qs]
    return JointTrajectory(t_s=tuple(ts), q_rad=tuple(qs), allowed_contacts=allowed)


@dataclass(frozen=True)
class Phase:
    """One step of running a plan: a stretch of its points, a grasp or release of ``object_id``,
    or the closed-loop pour (``pours``: the plan's Pour segments it replaces)."""

    kind: Literal["run", "grasp", "release", "pour"]
    points: tuple[TrajectoryPoint, ...] = ()
    object_id: str = ""
    allowed: tuple[str, ...] = ()
    pours: tuple[Segment, ...] = ()


def phases(plan: PlanReply) -> list[Phase]:
    """Cut a plan where the gripper acts and where it pours: a grasp where a segment starts holding
    an object, a release where one stops, one pour for each run of Pour segments, and the points
    in between as runs. A run may touch the object that its grasp or release concerns (the fingers
    close on it at the end, or open beside it at the start); anything else is an unexpected contact."""
    pts, segs = plan.points, plan.segments
    out: list[Phase] = []
    cur, held = 0, ""
    allowed: set[str] = set()

    def run_to(end: int) -> None:
        nonlocal cur, allowed
        if end > cur:
            out.append(Phase("run", tuple(pts[cur : end + 1]), allowed=tuple(sorted(allowed))))
        cur, allowed = end, set()

    i = 0
    while i < len(segs):
        s = segs[i]
        if s.operator == POUR_OPERATOR:
            j = i
            while j < len(segs) and segs[j].operator == POUR_OPERATOR:
                j += 1
            run_to(s.start)
            out.append(Phase("pour", object_id=held, pours=tuple(segs[i:j])))
            cur, i = segs[j - 1].end, j
            continue
        if s.holding != held:
            if held:
                run_to(s.start)
                out.append(Phase("release", object_id=held))
                allowed = {held}
            if s.holding:
                allowed.add(s.holding)
                run_to(s.start)
                out.append(Phase("grasp", object_id=s.holding))
            held = s.holding
        i += 1
    run_to(len(pts) - 1)
    return out


GRIP_TIMEOUT_S = 2.0
"""Sim seconds a grasp may take to hold its object, or a release to let go and open."""
GRIP_SETTLE_S = 0.2


def grasp(arm: Arm, clock: Clock, obj: str) -> None:
    """Close the fingers (or switch the vacuum on) and wait until the sim's tool state holds ``obj``."""
    st = arm.tool_state()
    if st.mounted is None:
        raise fail("execution_failed", f"grasp of {obj}: no tool is mounted", object_id=obj)
    tool = st.mounted
    st = arm.suction(True) if tool == "suction" else arm.grip(True)
    st = _await_tool(arm, clock, st, lambda s: s.held_object == obj)
    if st.held_object != obj:
        arm.stop()
        raise fail("execution_failed", f"grasp of {obj} with the {tool}: not held after {GRIP_TIMEOUT_S:g} s "
                   f"(holding {st.held_object or 'nothing'}); the arm is stopped", object_id=obj)
    clock.sleep_s(GRIP_SETTLE_S)  # a grasp that slips at once (pushed too hard) shows here, not mid-carry
    if arm.tool_state().held_object != obj:
        arm.stop()
        raise fail("execution_failed", f"grasp of {obj} with the {tool}: it slipped out right after the grasp",
                   object_id=obj)


def release(arm: Arm, clock: Clock, obj: str) -> None:
    """Open the fingers (or switch the vacuum off) and wait until ``obj`` is let go and the fingers are open."""
    st = arm.tool_state()
    tool = st.mounted
    if tool is None:
        raise fail("execution_failed", f"release of {obj}: no tool is mounted", object_id=obj)
    st = arm.suction(False) if tool == "suction" else arm.grip(False)
    wide = 0.0 if tool == "suction" else load_tools().tools[tool].max_grip_width_m - OPEN_TOL_M
    st = _await_tool(arm, clock, st, lambda s: s.held_object is None and s.opening_m >= wide)
    if st.held_object is not None or st.opening_m < wide:
        arm.stop()
        raise fail("execution_failed", f"release of {obj} with the {tool}: still holding "
                   f"{st.held_object or 'nothing'}, open {st.opening_m * 1e3:.0f} mm after {GRIP_TIMEOUT_S:g} s",
                   object_id=obj)


def _await_tool(arm: Arm, clock: Clock, st: ToolState, done: Callable[[ToolState], bool]) -> ToolState:
    """Poll the tool state until ``done`` holds or ``GRIP_TIMEOUT_S`` of sim time passes; the last state."""
    t_end = clock.now_s() + GRIP_TIMEOUT_S
    while not done(st) and clock.now_s() <= t_end:
        clock.sleep_s(0.05)
        st = arm.tool_state()
    return st


OPEN_TOL_M = 0.004


def run_checked(arm: Arm, points: Sequence[TrajectoryPoint], what: str, allowed: tuple[str, ...] = ()) -> float:
    """Run ``points`` from the arm's current joints; returns the max tracking error (rad)."""
    if not points:
        return 0.0
    res = arm.run(trajectory(points, arm.joints(), allowed))
    if res.slipped:
        arm.stop()
        raise fail("execution_failed", f"{what}: {', '.join(res.slipped)} slipped out of the grasp (pushed past the "
                   "tool's grip force limit); the arm is stopped", object_id=res.slipped[0])
    if res.contacts:
        arm.stop()
        touched = ", ".join(f"{c.robot_part} with {c.other}" for c in res.contacts)
        raise fail("execution_failed", f"{what}: unexpected contact of {touched}; the arm is stopped")
    if res.max_tracking_error_rad > TRACKING_LIMIT_RAD:
        arm.stop()
        raise fail("execution_failed", f"{what}: tracking error {res.max_tracking_error_rad:.3f} rad exceeds "
                   f"{TRACKING_LIMIT_RAD} rad; the arm is stopped")
    if not res.completed:
        raise fail("execution_failed", f"{what}: the trajectory did not complete")
    return float(res.max_tracking_error_rad)


def pour(arm: Arm, clock: Clock, sensors: Sensors, spec: PourSpec, path: Sequence[Joints], tilt_max_rad: float,
         config: PourConfig | None = None) -> PourOutcome:
    """Closed-loop pour from the current (upright) pose at the start of ``path``: the plan's Pour
    segment, joint configurations evenly spaced in tilt about the lip from 0 to ``tilt_max_rad``.
    The controller's tilt rate becomes a rate along that path, so the lip stays over the target's
    opening; returns upright. Raises SkillError (before tilting when the path cannot reach the
    tilt this fill needs)."""
    lw = load_labware()
    kind = lw.kinds[lw.kind_of(spec.source)]
    rg = load_reagents().get(spec.reagent)
    r, h = interior_radius_m(kind), kind.height_m
    q_path = np.asarray(path, float)
    if len(q_path) < 2 or tilt_max_rad <= 0:
        raise fail("invalid_request", "the plan's Pour segment has no tilt to follow")
    step = tilt_max_rad / (len(q_path) - 1)
    onset = lambda g: onset_tilt_rad(r, h, spec.source_volume_ml - g / rg.density_g_ml)  # noqa: E731
    need = onset(spec.target_g)
    if need > tilt_max_rad:
        raise fail("infeasible", f"pouring {spec.target_g:.2f} g from {spec.source} ({spec.source_volume_ml:g} mL in it) "
                   f"needs a tilt of {math.degrees(need):.0f} deg; the planned pour reaches "
                   f"{math.degrees(tilt_max_rad):.0f} deg", object_id=spec.source)
    first = sensors.scale()
    cfg = (config or PourConfig()).scheduled(rg.viscosity_cp)
    cfg = PourConfig(**{**cfg.__dict__, "delay_s": cfg.delay_s - 0.081 + first.delay_s,  # published filter delay
                        "max_tilt_rad": min(cfg.max_tilt_rad, tilt_max_rad)})
    ctl = PourController(spec.target_g, onset, cfg)
    waypoints: tuple[Joints, ...] = tuple(tuple(float(x) for x in q) for q in q_path)  # type: ignore[misc]
    dt = 1.0 / cfg.rate_hz
    _settle_at_start(arm, clock, waypoints, dt, spec.source)
    t_end = clock.now_s() + cfg.timeout_s + 30.0
    while not ctl.done:
        if clock.now_s() > t_end:
            arm.stop()
            raise fail("timeout", f"pour from {spec.source} did not finish", object_id=spec.source)
        reading = sensors.scale()
        tilt = nearest_on_path(q_path, np.asarray(arm.joints(), float)) * step
        cmd = ctl.update(reading.header.stamp_ns * 1e-9, reading.mass_g, tilt)
        arm.path_rate(waypoints, cmd.tilt_rate_rad_s / step, dt * 2)
        clock.sleep_s(dt)
    arm.path_rate(waypoints, 0.0, dt)
    settled = sensors.scale()
    poured = settled.mass_g - first.mass_g
    if ctl.timed_out:
        raise fail("timeout", f"pour from {spec.source}: {poured:.2f} g of {spec.target_g:.2f} g after "
                   f"{cfg.timeout_s:g} s", object_id=spec.source)
    return PourOutcome(target_g=round(spec.target_g, 4), poured_g=round(poured, 4),
                       error_g=round(poured - spec.target_g, 4))


def _settle_at_start(arm: Arm, clock: Clock, waypoints: tuple[Joints, ...], dt: float, source: str) -> None:
    """Hold the pour path's first point until the arm is within POUR_START_TOL_RAD of it; raises
    SkillError (execution_failed, before any tilt) when it is not there within POUR_SETTLE_S."""
    start = np.asarray(waypoints[0], float)
    deadline = clock.now_s() + POUR_SETTLE_S
    while (err := float(np.max(np.abs(np.asarray(arm.joints(), float) - start)))) > POUR_START_TOL_RAD:
        if clock.now_s() > deadline:
            arm.stop()
            raise fail("execution_failed", f"pour from {source}: the arm is {err:.4f} rad from the pour's start after "
                       f"{POUR_SETTLE_S:g} s (tolerance {POUR_START_TOL_RAD:g} rad); nothing was tilted",
                       object_id=source)
        arm.path_rate((waypoints[0], waypoints[0]), 0.0, dt * 2)  # a path of one point: hold exactly there
        clock.sleep_s(dt)


def execute_plan(arm: Arm, clock: Clock, sensors: Sensors, plan: PlanReply, spec: PourSpec | None
                 ) -> PourOutcome | None:
    """Run a plan phase by phase (``phases``): its motions monitored, grasps and releases confirmed
    by the sim's tool state, and where it pours, the closed-loop pour to ``spec`` instead of the
    planned tilt. Raises SkillError naming the phase that failed."""
    outcome: PourOutcome | None = None
    what = "the start"
    for ph in phases(plan):
        if ph.kind == "run":
            run_checked(arm, ph.points, f"motion after {what}", ph.allowed)
        elif ph.kind == "grasp":
            grasp(arm, clock, ph.object_id)
            what = f"the grasp of {ph.object_id}"
        elif ph.kind == "release":
            release(arm, clock, ph.object_id)
            what = f"the release of {ph.object_id}"
        else:
            if spec is None:
                raise fail("invalid_request", "the plan pours but the request gives no pour target")
            tilt_up = ph.pours[0]
            path = [plan.points[k].q_rad for k in range(tilt_up.start, tilt_up.end + 1)]
            outcome = pour(arm, clock, sensors, spec, path, math.radians(tilt_up.tilt_deg))
            what = "the pour"
    return outcome
