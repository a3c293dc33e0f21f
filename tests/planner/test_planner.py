"""End-to-end planning on seeded scenes, checked independently through the MuJoCo arm model."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch

from models import ARM_JOINTS, ARM_MJCF, FLANGE_SITE, load_layout, load_tools
from schemas.base import Error, Pose
from schemas.planner import MoveGoal, ObjectState, PlanReply, PlanRequest, WorldState
from services.planner.optimizer import OptimizerCfg
from services.planner.planner import plan
from services.planner.scenes import Q_HOME, random_scene
from services.planner.world import object_by_id

torch.set_num_threads(1)
CFG = replace(OptimizerCfg(), particles=64, max_steps=60)


class MjArm:
    """TCP poses from MuJoCo's own kinematics of models/fr5.xml (not the planner's FK)."""

    def __init__(self, tool: str) -> None:
        self.m = mujoco.MjModel.from_xml_path(str(ARM_MJCF))
        self.d = mujoco.MjData(self.m)
        self.adr = [self.m.jnt_qposadr[self.m.joint(j).id] for j in ARM_JOINTS]
        self.site = self.m.site(FLANGE_SITE).id
        self.tcp = load_tools().tools[tool].flange_to_tcp_m

    def T_tcp(self, q: tuple[float, ...]) -> np.ndarray:
        self.d.qpos[self.adr] = q
        mujoco.mj_kinematics(self.m, self.d)
        T = np.eye(4)
        T[:3, :3] = self.d.site_xmat[self.site].reshape(3, 3)
        T[:3, 3] = self.d.site_xpos[self.site] + T[:3, 2] * self.tcp
        return T


def _T_obj(o: ObjectState) -> np.ndarray:
    w, x, y, z = o.pose.quat_wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, o.pose.position_m
    return T


def _plan(task: str, seed: int) -> tuple[PlanReply, WorldState, str]:
    world, goal, tool = random_scene(task, seed)
    r = plan(PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=Q_HOME, seed=seed), CFG)
    assert isinstance(r, PlanReply), r
    return r, world, tool


def _grasp(r: PlanReply, arm: MjArm, world: WorldState, object_id: str) -> tuple[np.ndarray, int]:
    """T_tcp_obj fixed at the grasp: the end of the first segment that touches the object."""
    seg = next(s for s in r.segments if s.operator in ("Pick", "SidePick") and s.holding == "")
    assert seg.object_id == object_id
    T_tcp = arm.T_tcp(r.points[seg.end].q_rad)
    return np.linalg.inv(T_tcp) @ _T_obj(object_by_id(world, object_id)), seg.end


def test_transfer_keeps_the_vessel_within_5_deg_during_every_carry() -> None:
    r, world, tool = _plan("transfer", 3)
    ops = [s.operator for s in r.segments]
    assert ops == ["MoveFree", "SidePick", "SidePick", "MoveHolding", "Pour", "Pour", "MoveHolding", "Place", "Place"]
    arm = MjArm(tool)
    T_tcp_obj, _ = _grasp(r, arm, world, "beaker_A")
    worst, pour_tilt, n = 0.0, 0.0, 0
    for s in r.segments:
        if s.holding != "beaker_A":
            continue
        for p in r.points[s.start : s.end + 1]:
            u = (arm.T_tcp(p.q_rad) @ T_tcp_obj)[:3, 2]
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, u[2]))))
            if s.operator == "Pour":
                pour_tilt = max(pour_tilt, tilt)
            else:
                worst = max(worst, tilt)
                n += 1
    assert n > 20  # the carry is densely sampled
    assert worst <= 5.0
    assert abs(pour_tilt - 75.0) < 0.5  # the Pour keyframe really tilts (75 deg by design)
    assert abs(r.stats.max_tilt_deg - worst) < 0.05  # the planner's own report agrees
    assert all(b.t_s > a.t_s for a, b in zip(r.points[:-1], r.points[1:], strict=True))


def test_move_puts_the_object_upright_inside_the_target_cell() -> None:
    r, world, tool = _plan("move", 4)
    goal_cell = random_scene("move", 4)[1].cell  # type: ignore[union-attr]
    oid = random_scene("move", 4)[1].object_id  # type: ignore[union-attr]
    arm = MjArm(tool)
    T_tcp_obj, _ = _grasp(r, arm, world, oid)
    place = [s for s in r.segments if s.operator == "Place" and s.holding == oid][-1]
    T_obj = arm.T_tcp(r.points[place.end].q_rad) @ T_tcp_obj
    o = object_by_id(world, oid)
    assert load_layout().grid.cell_at(T_obj[0, 3], T_obj[1, 3]) == goal_cell
    assert abs(T_obj[2, 3] - o.height_m / 2) < 2e-3  # standing on the table
    assert T_obj[2, 2] > math.cos(math.radians(5.0))
    assert r.points[0].q_rad == pytest.approx(Q_HOME)


def test_stir_places_the_vessel_on_the_stirrer_and_drops_the_bar_in_it() -> None:
    r, world, tool = _plan("stir", 2)
    assert r.segments[-1].operator == "Stir" and r.segments[-1].object_id == "flask_A"
    arm = MjArm(tool)
    T_tcp_flask, _ = _grasp(r, arm, world, "flask_A")
    place = [s for s in r.segments if s.operator == "Place" and s.holding == "flask_A"][-1]
    T_flask = arm.T_tcp(r.points[place.end].q_rad) @ T_tcp_flask
    st = load_layout().equipment["stirrer"]
    cx, cy = load_layout().grid.centre(st.cell)
    flask = object_by_id(world, "flask_A")
    assert abs(T_flask[0, 3] - cx) <= st.size_m[0] / 2 - flask.radius_m + 1e-3
    assert abs(T_flask[1, 3] - cy) <= st.size_m[1] / 2 - flask.radius_m + 1e-3
    assert abs(T_flask[2, 3] - (st.size_m[2] + flask.height_m / 2)) < 2e-3
    # the bar, released where its MoveHolding ends, hangs over the flask's opening
    pick_bar = [s for s in r.segments if s.operator == "Pick" and s.object_id == "stirbar_A" and s.holding == ""][0]
    T_tcp_bar = np.linalg.inv(arm.T_tcp(r.points[pick_bar.end].q_rad)) @ _T_obj(object_by_id(world, "stirbar_A"))
    carry = [s for s in r.segments if s.operator == "MoveHolding" and s.holding == "stirbar_A"][0]
    T_bar = arm.T_tcp(r.points[carry.end].q_rad) @ T_tcp_bar
    assert math.hypot(T_bar[0, 3] - T_flask[0, 3], T_bar[1, 3] - T_flask[1, 3]) <= flask.opening_radius_m
    assert T_bar[2, 3] > T_flask[2, 3] + flask.height_m / 2


def test_impossible_goal_fails_with_a_diagnostic() -> None:
    world, _, _ = random_scene("move", 5)
    # a wall of boxes filling G12 leaves no room for the placement
    x, y = load_layout().grid.centre("G12")
    wall = ObjectState(id="box_D", kind="box", primitive="box", size_m=(0.15, 0.18, 0.3), pose=Pose(position_m=(x, y, 0.15)))
    objs = tuple(o for o in world.objects if load_layout().grid.cell_at(*o.pose.position_m[:2]) != "G12")
    world = WorldState(objects=objs + (wall,), equipment=world.equipment)
    oid = objs[0].id
    cfg = replace(CFG, particles=32, max_steps=10)
    r = plan(
        PlanRequest(world=world, goal=MoveGoal(object_id=oid, cell="G12"), tool="three_finger", q_start_rad=Q_HOME, seed=0),
        cfg,
    )
    assert isinstance(r, Error)
    assert r.code == "planning_failed"
    # the tall box fills the cell: the arm (robot_world) or the vessel (held_world) would hit it
    assert ("robot_world" in r.message or "held_world" in r.message) and "after 4 attempts" in r.message
    assert "0 particles satisfied it" in r.message


def test_unknown_object_and_tool_are_typed_errors() -> None:
    world, _, _ = random_scene("move", 0)
    r = plan(
        PlanRequest(world=world, goal=MoveGoal(object_id="beaker_Z", cell="G1"), tool="three_finger", q_start_rad=Q_HOME),
        CFG,
    )
    assert isinstance(r, Error) and r.code == "unknown_object" and "beaker_Z" in r.message
    r2 = plan(
        PlanRequest(world=world, goal=MoveGoal(object_id="beaker_Z", cell="G1"), tool="spatula", q_start_rad=Q_HOME), CFG
    )
    assert isinstance(r2, Error) and r2.code == "invalid_request" and r2.field == "tool"
