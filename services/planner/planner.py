"""The planner's entry point: PlanRequest -> PlanReply | Error, with up to 3 retries.

from services.planner.planner import plan
reply = plan(request)           # PlanReply, or schemas.base.Error naming what failed
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import msgspec
import numpy as np
import torch
from torch import Tensor

from schemas.base import Error, Pose
from schemas.planner import (
    PlacedObject,
    PlanReply,
    PlanRequest,
    PlanStats,
    RackGoal,
    Segment,
    StirGoal,
    TrajectoryPoint,
)
from services.planner.capture import record_failure
from services.planner.evaluator import CONSTRAINTS, Evaluator
from services.planner.explain import Contact, worst_contact
from services.planner.geometry import G_TIP
from services.planner.ik import ik_all
from services.planner.kinematics import ArmKinematics
from services.planner.optimizer import OptimizerCfg, Result, optimise
from services.planner.problem import POUR_STEP_DEG, Problem
from services.planner.rack import START_TOL_DEG, START_TOL_M, dock_error
from services.planner.robot import RobotModel
from services.planner.se3 import R_to_quat, axis_angle, make_T, rotation_angle
from services.planner.skeletons import build_problem, tools_for
from services.planner.verify import Waypoint, first_collision
from services.planner.world import (
    TABLE_ID,
    RequestError,
    Scene,
    build_world,
    exact_where_touching,
    object_by_id,
    pose_to_T,
    scene_from_request,
)

log = logging.getLogger("autochem.planner")
RETRIES = 3
MAX_JOINT_STEP_RAD = 0.02
JOINT_SPEED_RAD_S = 0.8
# docking is slow and straight: the coupling's locating pins need the flange square to the face
CARTESIAN_SPEED_M_S = 0.05
CARTESIAN_STEP_M = 0.005
# consecutive IK solutions along a 5 mm step further apart than this are a branch switch, not motion
MAX_IK_JUMP_RAD = 0.1
DEFAULT_PARTICLES = OptimizerCfg().particles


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
        t = torch.linspace(0, 1, n + 1, dtype=knots.dtype, device=knots.device)[1:, None]
        piece = a + (b - a) * t
        piece[-1] = b  # exactly the knot: a + (b - a) * 1 may differ from b in the last bit
        out.append(piece)
    return torch.cat(out)


def cartesian_path(kin: ArmKinematics, qa: torch.Tensor, qb: torch.Tensor) -> tuple[torch.Tensor, str | None]:
    """Joint configurations (n, 6) whose TCP moves on the straight line (constant-rate rotation)
    from FK(qa) to FK(qb), ``CARTESIAN_STEP_M`` apart, each the IK branch nearest the previous.

    Returns (path, None), or (the joint-linear chord, reason) when the line leaves the workspace
    or needs a branch switch."""
    Ta, Tb = kin.tcp_pose(qa).double(), kin.tcp_pose(qb).double()
    Ra, Rb = Ta[:3, :3], Tb[:3, :3]
    dist = float(torch.linalg.norm(Tb[:3, 3] - Ta[:3, 3]))
    ang = float(rotation_angle(Ra, Rb))
    n = max(1, math.ceil(dist / CARTESIAN_STEP_M), math.ceil(ang / 0.01))
    s = torch.linspace(0, 1, n + 1, dtype=torch.float64, device=qa.device)
    p = Ta[:3, 3] + s[:, None] * (Tb[:3, 3] - Ta[:3, 3])
    if ang > 1e-9:
        Rr = Ra.T @ Rb
        w = torch.stack([Rr[2, 1] - Rr[1, 2], Rr[0, 2] - Rr[2, 0], Rr[1, 0] - Rr[0, 1]])
        R = Ra @ axis_angle((w / w.norm()).expand(n + 1, 3), s * ang)
    else:
        R = Ra.expand(n + 1, 3, 3)
    path, why = _follow(kin, qa, qb, make_T(R, p), lambda i: f"{i * dist / n * 1000:.0f} mm along the line")
    return (_dense(path), None) if why is None else (path, why)


def pivot_path(kin: ArmKinematics, qa: torch.Tensor, qb: torch.Tensor, pivot: tuple[float, float, float]
               ) -> tuple[torch.Tensor, str | None]:
    """Joint configurations (n, 6) that turn the TCP about the fixed point ``pivot`` (the pour lip)
    from FK(qa) to FK(qb) at a constant rate, ``POUR_STEP_DEG`` apart (so the points are evenly
    spaced in the tilt), each the IK branch nearest the previous. Returns (path, None) or (the
    joint-linear chord, reason)."""
    Ta, Tb = kin.tcp_pose(qa).double(), kin.tcp_pose(qb).double()
    Ra, Rb = Ta[:3, :3], Tb[:3, :3]
    ang = float(rotation_angle(Ra, Rb))
    n = max(1, math.ceil(math.degrees(ang) / POUR_STEP_DEG - 1e-9))
    s = torch.linspace(0, 1, n + 1, dtype=torch.float64, device=qa.device)
    Rw = Rb @ Ra.T  # the rotation in the base frame
    w = torch.stack([Rw[2, 1] - Rw[1, 2], Rw[0, 2] - Rw[2, 0], Rw[1, 0] - Rw[0, 1]])
    Rs = axis_angle((w / w.norm().clamp_min(1e-12)).expand(n + 1, 3), s * ang)  # (n + 1, 3, 3)
    c = torch.tensor(pivot, dtype=torch.float64, device=qa.device)
    p = c + (Rs @ (Ta[:3, 3] - c)[:, None])[..., 0]
    return _follow(kin, qa, qb, make_T(Rs @ Ra, p), lambda i: f"{math.degrees(ang) * i / n:.0f} deg into the pour")


def _follow(kin: ArmKinematics, qa: torch.Tensor, qb: torch.Tensor, T: torch.Tensor, where: Callable[[int], str]
            ) -> tuple[torch.Tensor, str | None]:
    """IK along TCP poses T (n + 1, 4, 4) from qa to qb, each the branch nearest the previous;
    (path, None), or (the joint-linear chord, reason) on a missing solution or a branch switch."""
    n = T.shape[0] - 1
    qs, valid = ik_all(kin, T.to(kin.dtype))  # (n + 1, 8, 6)
    out = [qa]
    for i in range(1, n):
        d = (qs[i] - out[-1]).abs().amax(-1)
        d = torch.where(valid[i], d, torch.full_like(d, math.inf))
        j = int(d.argmin())
        if not math.isfinite(float(d[j])):
            return _dense(torch.stack([qa, qb])), f"no IK solution {where(i)}"
        if float(d[j]) > MAX_IK_JUMP_RAD:
            return _dense(torch.stack([qa, qb])), f"IK branch switch {where(i)}"
        out.append(qs[i, j])
    if float((qb - out[-1]).abs().max()) > MAX_IK_JUMP_RAD:
        return _dense(torch.stack([qa, qb])), "the path's end is on another IK branch"
    out.append(qb)
    return torch.stack(out), None


def build_trajectory(ev: Evaluator, res: Result, goal_is_stir: str) -> Trajectory:
    """The chosen particle's motion, densely sampled and re-checked on every waypoint."""
    pb = ev.pb
    i = res.index
    P = {k: v[i : i + 1] for k, v in res.P.items()}
    Q, V = res.Q[i : i + 1], res.V[i : i + 1]
    qs: list[torch.Tensor] = []
    segs: list[Segment] = []
    wps: list[Waypoint] = []
    slow: list[bool] = []
    tilt = 0.0
    violation: str | None = None
    for s in pb.segments:
        if s.cartesian or s.pivot is not None:
            k = ev.knots(s, Q, V)[0]
            if s.pivot is not None:
                X, why = pivot_path(ev.kin, k[0], k[-1], s.pivot)
            else:
                X, why = cartesian_path(ev.kin, k[0], k[-1])
            if why is not None and violation is None:
                violation = f"{s.operator} ({'about the lip' if s.pivot else 'straight line'}: {why})"
        else:
            X = _dense(ev.knots(s, Q, V)[0])
        with torch.no_grad():
            terms = ev.segment_terms(s, X[None], P)
        for name, (_, v) in terms.items():
            if float(v[0]) > 0 and violation is None:
                violation = f"{s.operator} ({name})"
        held = None
        if s.held is not None:
            Tto = s.held.T_tcp_obj(P)[0]
            held = (object_by_id(pb.world, s.held.object_id), Tto.double().cpu().numpy())
            if s.upright:
                R = ev.robot.frames(X)[:, 7, :3, :3]
                uz = (R @ Tto[:3, 2])[:, 2].clamp(-1, 1)
                tilt = max(tilt, math.degrees(float(torch.arccos(uz).max())))
        poses = {d.obj.id: d.T_base_obj(P)[0].detach().double().cpu().numpy() for d in s.dynamic}
        start = sum(len(x) for x in qs) - (1 if qs else 0)
        body = X if not qs else X[1:]
        qs.append(body)
        slow += [s.cartesian] * len(body)
        reach = {d.obj.id: d.T_base_obj(P)[0].detach().double().cpu().numpy() for d in s.reach}
        wps += [
            Waypoint(q.double().cpu().numpy(), held, {**poses, **reach}, s.absent, frozenset(reach), s.reach_tool)
            for q in X
        ]
        segs.append(
            Segment(
                operator=s.operator,
                start=start,
                end=start + len(X) - 1,
                object_id=s.object_id,
                holding=s.held.object_id if s.held else "",
                tilt_deg=s.tilt_deg,
            )
        )
    qt = torch.cat(qs)
    q = qt.double().cpu().numpy()
    if goal_is_stir:
        segs.append(Segment(operator="Stir", start=len(q) - 1, end=len(q) - 1, object_id=goal_is_stir))
    dt = np.abs(np.diff(q, axis=0)).max(axis=1) / JOINT_SPEED_RAD_S
    if any(slow):
        p = ev.kin.tcp_pose(qt)[:, :3, 3].double().cpu().numpy()
        dt_cart = np.linalg.norm(np.diff(p, axis=0), axis=1) / CARTESIAN_SPEED_M_S
        dt = np.where(np.array(slow[1:]), np.maximum(dt, dt_cart), dt)
    t = np.concatenate([[0.0], np.cumsum(np.maximum(dt, 1e-3))])
    return Trajectory(q, t, segs, tilt, violation, wps)


def placed_objects(pb: Problem, P: dict[str, torch.Tensor]) -> tuple[PlacedObject, ...]:
    """Where the plan leaves each object it moves (one particle's parameters ``P``)."""
    out = []
    for oid, fn in sorted(pb.poses.items()):
        T = fn(P)[0].detach().double().cpu()
        q = R_to_quat(T[:3, :3])
        out.append(PlacedObject(object_id=oid, pose=Pose(position_m=tuple(float(x) for x in T[:3, 3]),  # type: ignore[arg-type]
                                                          quat_wxyz=tuple(float(x) for x in q))))  # type: ignore[arg-type]
    return tuple(out)


def diagnose(satisfied: dict[str, int]) -> str:
    """The constraint that the fewest particles satisfied, named for the error message."""
    name = min(CONSTRAINTS, key=lambda c: satisfied.get(c, 0))
    return f"{name} ({satisfied.get(name, 0)} particles satisfied it)"


def _retreat_start_error(req: PlanRequest, robot: RobotModel) -> Error | None:
    """A retreat starts with the flange on the coupling face; else an Error naming q_start_rad."""
    assert isinstance(req.goal, RackGoal)
    q0 = torch.tensor(req.q_start_rad, dtype=torch.float64, device=robot.device)
    kin = ArmKinematics(0.0, dtype=torch.float64, device=robot.device)
    dist, ang = dock_error(kin.flange_pose(q0), req.goal.tool)
    if dist <= START_TOL_M and ang <= START_TOL_DEG:
        return None
    return Error(
        code="invalid_request",
        field="q_start_rad",
        message=f"retreat from the {req.goal.tool} slot: the flange is {dist * 1000:.1f} mm / {ang:.1f} deg from its "
        f"coupling face (a retreat starts docked, within {START_TOL_M * 1000:.0f} mm / {START_TOL_DEG:.0f} deg)",
    )


def plan(req: PlanRequest, cfg: OptimizerCfg | None = None) -> PlanReply | Error:
    """Plan a goal in a World State. Every failure is an ``Error`` naming its cause (the request
    id and ``service`` are filled in)."""
    r = _plan(req, cfg)
    if isinstance(r, Error):
        r = msgspec.structs.replace(r, service=r.service or "planner", request_id=r.request_id or req.header.request_id)
        record_failure(req, r)
    return r


def request_scene(req: PlanRequest) -> Scene | Error:
    """The planner's Scene of a request, or the Error for a tool its goal cannot use or a World State
    the planner cannot take (errors in it, an object the goal names that it lacks)."""
    if req.tool not in tools_for(req.goal):
        return Error(
            code="invalid_request",
            message=f"unknown tool {req.tool!r} for {type(req.goal).__name__}; tools: "
            f"{', '.join(map(repr, tools_for(req.goal)))}",
            field="tool",
        )
    try:
        return scene_from_request(req.world, req.goal, req.tool)
    except RequestError as e:
        return e.error


def exact_around_start(scene: Scene, robot: RobotModel, q0: Tensor) -> tuple[Scene, tuple[str, ...]]:
    """The scene with the margin dropped from every object the start configuration q0 (6,) rad
    already reaches into (``world.exact_where_touching``); -> (scene, their ids)."""
    solid = robot.spheres.group != G_TIP
    return exact_where_touching(scene, robot.centers(robot.frames(q0))[solid], robot.radii[solid])


def _plan(req: PlanRequest, cfg: OptimizerCfg | None) -> PlanReply | Error:
    t0 = time.perf_counter()
    scene = request_scene(req)
    if isinstance(scene, Error):
        return scene
    cfg = cfg or OptimizerCfg()
    if req.particles:
        cfg = replace(cfg, particles=req.particles)
    if req.max_steps:
        cfg = replace(cfg, max_steps=req.max_steps)
    cfg = replace(cfg, max_tilt_deg=req.max_tilt_deg)
    robot = RobotModel.shared(req.tool, str(cfg.device))
    if isinstance(req.goal, RackGoal) and req.goal.action == "retreat":
        bad = _retreat_start_error(req, robot)
        if bad is not None:
            return bad
    q0 = torch.tensor(req.q_start_rad, dtype=robot.kin.dtype, device=robot.device)
    scene, near = exact_around_start(scene, robot, q0)
    if near:
        log.info("the start configuration is within the collision margin of %s: planned with their exact shapes",
                 ", ".join(near))
    stir = req.goal.vessel if isinstance(req.goal, StirGoal) else ""
    deadline = t0 + req.time_budget_s
    last: dict[str, int] = {}
    reason = ""
    reason_contact: Contact | None = None
    steps = 0
    for attempt in range(1 + RETRIES):
        try:
            pb: Problem = build_problem(
                scene,
                req.goal,
                req.tool,
                cfg.particles * cfg.oversample,
                seed=req.seed * 1009 + attempt,
                dtype=robot.kin.dtype,
                device=robot.device,
            )
        except KeyError as e:
            return Error(code="unknown_object", message=str(e).strip("'\""))
        except ValueError as e:
            return Error(code="infeasible", message=str(e))
        if attempt == 0:  # the picked objects and where they stand are the same in every attempt
            scene, near_held = exact_around_held(scene, pb)
            if near_held:
                log.info("an object the plan picks stands within the collision margin of %s: planned with their "
                         "exact shapes", ", ".join(near_held))
        static = build_world(scene, exclude=pb.moved, dtype=robot.kin.dtype, device=robot.device)
        ev = Evaluator(pb, robot, static, q0, cfg)
        found: list[Trajectory] = []

        def accept(res: Result, ev: Evaluator = ev, found: list[Trajectory] = found, scene: Scene = scene) -> str | None:
            traj = build_trajectory(ev, res, stir)
            why = traj.violation or first_collision(robot, scene, traj.waypoints)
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
                placed=placed_objects(ev.pb, {k: v[res.index : res.index + 1] for k, v in res.P.items()}),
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
            reason, reason_contact = f"the final check rejected every candidate, the last at {res.rejected}", None
        elif res.dense_rejected and not reason:
            reason_contact = worst_contact(ev, res)
            reason = (f"the particles that met every constraint at the sampled waypoints failed the dense re-check "
                      f"({res.dense_rejected}){_where(reason_contact)}")
        if time.perf_counter() > deadline:
            contact = worst_contact(ev, res)
            return Error(
                code="timeout",
                message=f"no plan within {req.time_budget_s:.0f} s after {attempt + 1} attempts; "
                f"hardest constraint: {diagnose(last)}{_where(contact)}",
                object_id=_touched(contact),
            )
    if reason:
        msg, contact = reason, reason_contact
    else:
        contact = worst_contact(ev, res)
        msg = f"no particle satisfied {diagnose(last)}{_where(contact)}"
    return Error(code="planning_failed", message=f"{type(req.goal).__name__}: {msg} after {1 + RETRIES} attempts",
                 object_id=_touched(contact))


def exact_around_held(scene: Scene, pb: Problem) -> tuple[Scene, tuple[str, ...]]:
    """The scene with the collision margin dropped from every object that an object the plan picks
    already reaches into where it stands (its sphere model at its resting pose, margins included);
    -> (scene, their ids). Two objects set out 5 mm apart stand inside each other's 10 mm margin, and
    every lift of either would otherwise violate held-world from its first waypoint; a plan's own
    targets are planned with their exact shapes in the same way."""
    near: list[str] = []
    seen: set[str] = set()
    for s in pb.segments:
        if s.held is None or s.held.object_id in seen:
            continue
        seen.add(s.held.object_id)
        T = pose_to_T(object_by_id(scene, s.held.object_id).pose, s.held.sphere_centers.dtype,
                      s.held.sphere_centers.device)
        C = s.held.sphere_centers @ T[:3, :3].T + T[:3, 3]
        scene, touched = exact_where_touching(scene, C, s.held.sphere_radii)
        near += [t for t in touched if t not in near]
    return scene, tuple(near)


def _where(contact: Contact | None) -> str:
    """"; closest particle: <its deepest contact>" for an error message, or "" if it touches nothing."""
    return f"; closest particle: {contact.describe()}" if contact is not None else ""


def _touched(contact: Contact | None) -> str | None:
    """What a failed plan's closest particle reaches into, for ``Error.object_id``: an object or a piece of
    equipment of the World State (the executive may move an object out of the way), never the table."""
    return contact.obstacle if contact is not None and contact.obstacle != TABLE_ID else None
