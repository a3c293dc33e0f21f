"""Trajectory execution with monitoring, and the closed-loop pour spliced into a planned Transfer.

A plan's points run on the sim as one joint trajectory, except the Pour segments: the arm runs
to the first Pour point (the vessel upright over the target), then ``PourController`` tilts the
wrist on the filtered scale weight until the target mass is reached and brings it back upright,
and the rest of the plan runs from there. The run aborts with an Error when the tracking error
exceeds ``TRACKING_LIMIT_RAD`` or the sim reports a contact the plan did not expect.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from models import load_labware, load_reagents
from models.vessels import interior_radius_m, onset_tilt_rad
from schemas.executive import PourOutcome
from schemas.planner import PlanReply, Segment, TrajectoryPoint
from schemas.sim import JointTrajectory
from schemas.skills import PourSpec
from services.skills.ports import Arm, Clock, Joints, Sensors, fail
from services.skills.pouring import PourConfig, PourController

TRACKING_LIMIT_RAD = 0.08
"""Largest joint tracking error (rad) tolerated while a trajectory runs; the sim's position
loops track planned trajectories far closer than this, so exceeding it means a collision or a
stall, not noise."""
JOIN_TOL_RAD = 1e-3
POUR_OPERATOR = "Pour"


def trajectory(points: Sequence[TrajectoryPoint], q_now: Joints) -> JointTrajectory:
    """Points as a sim trajectory starting at t = 0 from ``q_now`` (prepended when the first point
    is elsewhere, with the time the fastest joint needs at 1 rad/s)."""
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
    return JointTrajectory(t_s=tuple(ts), q_rad=tuple(qs))


def split_at_pour(plan: PlanReply) -> tuple[list[TrajectoryPoint], list[Segment], list[TrajectoryPoint]]:
    """(points up to the first Pour point, the Pour segments, points from after the last one)."""
    pours = [s for s in plan.segments if s.operator == POUR_OPERATOR]
    pts = list(plan.points)
    if not pours:
        return pts, [], []
    first, last = min(s.start for s in pours), max(s.end for s in pours)
    return pts[: first + 1], pours, pts[last:]


def run_checked(arm: Arm, points: Sequence[TrajectoryPoint], what: str) -> float:
    """Run ``points`` from the arm's current joints; returns the max tracking error (rad)."""
    if not points:
        return 0.0
    res = arm.run(trajectory(points, arm.joints()))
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


def pour(arm: Arm, clock: Clock, sensors: Sensors, spec: PourSpec, tilt_sign: float,
         config: PourConfig | None = None) -> PourOutcome:
    """Closed-loop pour from the current (upright) pose; returns upright. Raises SkillError."""
    lw = load_labware()
    kind = lw.kinds[lw.kind_of(spec.source)]
    rg = load_reagents().get(spec.reagent)
    r, h = interior_radius_m(kind), kind.height_m
    first = sensors.scale()
    cfg = (config or PourConfig()).scheduled(rg.viscosity_cp)
    cfg = PourConfig(**{**cfg.__dict__, "delay_s": cfg.delay_s - 0.081 + first.delay_s})  # published filter delay
    ctl = PourController(spec.target_g, lambda g: onset_tilt_rad(r, h, spec.source_volume_ml - g / rg.density_g_ml),
                         cfg)
    q0 = arm.joints()[5]
    dt = 1.0 / cfg.rate_hz
    t_end = clock.now_s() + cfg.timeout_s + 30.0
    while not ctl.done:
        if clock.now_s() > t_end:
            arm.stop()
            raise fail("timeout", f"pour from {spec.source} did not finish", object_id=spec.source)
        reading = sensors.scale()
        tilt = abs(arm.joints()[5] - q0)
        cmd = ctl.update(reading.header.stamp_ns * 1e-9, reading.mass_g, tilt)
        arm.wrist_rate(tilt_sign * cmd.tilt_rate_rad_s, dt * 2)
        clock.sleep_s(dt)
    arm.wrist_rate(0.0, dt)
    settled = sensors.scale()
    poured = settled.mass_g - first.mass_g
    if ctl.timed_out:
        raise fail("timeout", f"pour from {spec.source}: {poured:.2f} g of {spec.target_g:.2f} g after "
                   f"{cfg.timeout_s:g} s", object_id=spec.source)
    return PourOutcome(target_g=round(spec.target_g, 4), poured_g=round(poured, 4),
                       error_g=round(poured - spec.target_g, 4))


def execute_plan(arm: Arm, clock: Clock, sensors: Sensors, plan: PlanReply, spec: PourSpec | None
                 ) -> PourOutcome | None:
    """Run a plan; where it pours and ``spec`` is given, pour closed-loop instead of the planned tilt."""
    before, pours, after = split_at_pour(plan)
    if not pours:
        run_checked(arm, before, "trajectory")
        return None
    if spec is None:
        raise fail("invalid_request", "the plan pours but the request gives no pour target")
    run_checked(arm, before, "approach to the pour")
    peak = max(range(pours[0].start, pours[-1].end + 1),
               key=lambda k: abs(plan.points[k].q_rad[5] - plan.points[pours[0].start].q_rad[5]))
    sign = math.copysign(1.0, plan.points[peak].q_rad[5] - plan.points[pours[0].start].q_rad[5])
    outcome = pour(arm, clock, sensors, spec, sign)
    run_checked(arm, after, "return from the pour")
    return outcome
