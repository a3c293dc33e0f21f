"""The planner's entry point: PlanRequest -> PlanReply | Error, with up to 3 retries.

from services.planner.planner import plan
reply = plan(request)           # PlanReply, or schemas.base.Error naming what failed
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from schemas.base import Error
from schemas.planner import PlanReply, PlanRequest, PlanStats, Segment, StirGoal, TrajectoryPoint
from services.planner.optimizer import CONSTRAINTS, Evaluator, OptimizerCfg, Result, optimise
from services.planner.problem import GRASP_MODE, Problem, build_problem
from services.planner.robot import RobotModel
from services.planner.verify import Waypoint, first_collision
from services.planner.world import build_world, object_by_id

RETRIES = 3
MAX_JOINT_STEP_RAD = 0.02
JOINT_SPEED_RAD_S = 0.8
DEFAULT_PARTICLES = 256


@dataclass
class Trajectory:
    """Dense joint path q (N, 6) rad with times t (N,) s, per-segment labels and the carry's worst tilt."""

    q: np.ndarray
    t: np.ndarray
    segments: list[Segment]
    max_tilt_deg: float
    violation: str | None
    waypoints: list[Waypoint]


def _dense(knots: torch.Tensor) -> torch.Tensor:
    """(n_k, 6) knots -> (n, 6) joint-linear samples no more than MAX_JOINT_STEP_RAD apart."""
    out = [knots[:1]]
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        n = max(1, math.ceil(float((b - a).abs().max()) / MAX_JOINT_STEP_RAD))
        t = torch.linspace(0, 1, n + 1, dtype=knots.dtype)[1:, None]
        out.append(a + (b - a) * t)
    return torch.cat(out)


def build_trajectory(ev: Evaluator, res: Result, goal_is_stir: str) -> Trajectory:
    """The chosen particle's motion, densely sampled and re-checked on every waypoint."""
    pb = ev.pb
    i = res.index
    P = {k: v[i : i + 1] for k, v in res.P.items()}
    Q, V = res.Q[i : i + 1], res.V[i : i + 1]
    qs: list[torch.Tensor] = []
    segs: list[Segment] = []
    wps: list[Waypoint] = []
    tilt = 0.0
    violation: str | None = None
    for s in pb.segments:
        X = _dense(ev.knots(s, Q, V)[0])
        with torch.no_grad():
            terms = ev.segment_terms(s, X[None], P)
        for name, (_, v) in terms.items():
            if float(v[0]) > 0 and violation is None:
                violation = f"{s.operator} ({name})"
        held = None
        if s.held is not None:
            Tto = s.held.T_tcp_obj(P)[0]
            held = (object_by_id(pb.world, s.held.object_id), Tto.double().numpy())
            if s.upright:
                R = ev.robot.frames(X)[:, 7, :3, :3]
                uz = (R @ Tto[:3, 2])[:, 2].clamp(-1, 1)
                tilt = max(tilt, math.degrees(float(torch.arccos(uz).max())))
        poses = {d.obj.id: d.T_base_obj(P)[0].detach().double().numpy() for d in s.dynamic}
        start = sum(len(x) for x in qs) - (1 if qs else 0)
        body = X if not qs else X[1:]
        qs.append(body)
        wps += [Waypoint(q.double().numpy(), held, poses) for q in X]
        segs.append(
            Segment(
                operator=s.operator,
                start=start,
                end=start + len(X) - 1,
                object_id=s.object_id,
                holding=s.held.object_id if s.held else "",
            )
        )
    q = torch.cat(qs).double().numpy()
    if goal_is_stir:
        segs.append(Segment(operator="Stir", start=len(q) - 1, end=len(q) - 1, object_id=goal_is_stir))
    dt = np.abs(np.diff(q, axis=0)).max(axis=1) / JOINT_SPEED_RAD_S
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return Trajectory(q, t, segs, tilt, violation, wps)


def diagnose(satisfied: dict[str, int]) -> str:
    """The constraint that the fewest particles satisfied, named for the error message."""
    name = min(CONSTRAINTS, key=lambda c: satisfied.get(c, 0))
    return f"{name} ({satisfied.get(name, 0)} particles satisfied it)"


def plan(req: PlanRequest, cfg: OptimizerCfg | None = None) -> PlanReply | Error:
    """Plan a goal in a World State. Every failure is an ``Error`` naming its cause."""
    t0 = time.perf_counter()
    if req.tool not in GRASP_MODE:
        return Error(
            code="invalid_request",
            message=f"unknown tool {req.tool!r}; tools: {', '.join(GRASP_MODE)}",
            field="tool",
            service="planner",
            request_id=req.header.request_id,
        )
    cfg = cfg or OptimizerCfg()
    if req.particles:
        cfg = replace(cfg, particles=req.particles)
    if req.max_steps:
        cfg = replace(cfg, max_steps=req.max_steps)
    cfg = replace(cfg, max_tilt_deg=req.max_tilt_deg)
    robot = RobotModel(req.tool)
    q0 = torch.tensor(req.q_start_rad, dtype=robot.kin.dtype)
    stir = req.goal.vessel if isinstance(req.goal, StirGoal) else ""
    deadline = t0 + req.time_budget_s
    last: dict[str, int] = {}
    reason = ""
    steps = 0
    for attempt in range(1 + RETRIES):
        try:
            pb: Problem = build_problem(
                req.world,
                req.goal,
                req.tool,
                cfg.particles * cfg.oversample,
                seed=req.seed * 1009 + attempt,
                dtype=robot.kin.dtype,
            )
        except KeyError as e:
            return Error(
                code="unknown_object", message=str(e).strip("'\""), service="planner", request_id=req.header.request_id
            )
        except ValueError as e:
            return Error(code="infeasible", message=str(e), service="planner", request_id=req.header.request_id)
        static = build_world(req.world, exclude=pb.moved, dtype=robot.kin.dtype)
        ev = Evaluator(pb, robot, static, q0, cfg)
        found: list[Trajectory] = []

        def accept(res: Result, ev: Evaluator = ev, found: list[Trajectory] = found) -> str | None:
            traj = build_trajectory(ev, res, stir)
            why = traj.violation or first_collision(robot, req.world, traj.waypoints)
            if why is None:
                found.append(traj)
            return why

        res = optimise(pb, robot, static, q0, cfg, deadline=deadline, accept=accept)
        steps += res.steps
        last = res.satisfied
        if res.index >= 0 and found:
            traj = found[-1]
            return PlanReply(
                header=req.header,
                points=tuple(
                    TrajectoryPoint(t_s=float(t), q_rad=tuple(float(x) for x in q))  # type: ignore[arg-type]
                    for t, q in zip(traj.t, traj.q, strict=True)
                ),
                segments=tuple(traj.segments),
                stats=PlanStats(
                    attempts=attempt + 1,
                    planning_time_s=time.perf_counter() - t0,
                    particles=cfg.particles,
                    steps=steps,
                    satisfied_particles=res.n_satisfied,
                    max_tilt_deg=traj.max_tilt_deg,
                ),
            )
        if res.rejected:
            reason = f"the final check rejected every candidate, the last at {res.rejected}"
        if time.perf_counter() > deadline:
            return Error(
                code="timeout",
                message=f"no plan within {req.time_budget_s:.0f} s after {attempt + 1} attempts; "
                f"hardest constraint: {diagnose(last)}",
                service="planner",
                request_id=req.header.request_id,
            )
    msg = reason or f"no particle satisfied {diagnose(last)}"
    return Error(
        code="planning_failed",
        message=f"{type(req.goal).__name__}: {msg} after {1 + RETRIES} attempts",
        service="planner",
        request_id=req.header.request_id,
    )
