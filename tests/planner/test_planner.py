"""End-to-end planning on seeded scenes, checked independently through the MuJoCo arm model."""

from __future__ import annotations

import math
from dataclasses import replace

import msgspec
import numpy as np
import pytest
import torch

from models import load_labware, load_layout
from schemas.base import Error
from schemas.perception import ObjectState
from schemas.planner import STIR_BAR_ID, MoveGoal, ParkGoal, PlanReply, PlanRequest
from services.planner.geometry import G_TIP, G_WRIST1, INFLATE_M
from services.planner.optimizer import OptimizerCfg
from services.planner.planner import exact_around_held, plan
from services.planner.robot import RobotModel
from services.planner.scenes import Q_HOME, labware_object, random_scene, walled_cell, world_state
from services.planner.skeletons import build_problem
from services.planner.world import Scene, object_by_id, scene_from_request
from tests.planner.mj import MjArm, T_of

torch.set_num_threads(1)
CFG = replace(OptimizerCfg(), particles=64, max_steps=60)


def _plan(task: str, seed: int) -> tuple[PlanReply, Scene, str]:
    world, goal, tool = random_scene(task, seed)
    r = plan(PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=Q_HOME, seed=seed), CFG)
    assert isinstance(r, PlanReply), r
    return r, scene_from_request(world, goal, tool), tool


def _grasp(r: PlanReply, arm: MjArm, world: Scene, object_id: str) -> tuple[np.ndarray, int]:
    """T_tcp_obj fixed at the grasp: the end of the first segment that touches the object."""
    seg = next(s for s in r.segments if s.operator in ("Pick", "SidePick") and s.holding == "")
    assert seg.object_id == object_id
    T_tcp = arm.T_tcp(r.points[seg.end].q_rad)
    return np.linalg.inv(T_tcp) @ T_of(object_by_id(world, object_id).pose), seg.end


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


def test_pour_turns_the_vessel_about_its_lip_over_the_target_opening() -> None:
    """The Pour segments (checked through MuJoCo's FK): evenly spaced in tilt, 1 deg apart, the lip
    (the rim point on the tilt side) fixed over the target's opening, and back at the very
    configuration the pour started from."""
    r, world, tool = _plan("transfer", 3)
    arm = MjArm(tool)
    T_tcp_obj, _ = _grasp(r, arm, world, "beaker_A")
    kind = load_labware().kinds["beaker"]
    target = object_by_id(world, r.segments[4].object_id)
    up, down = r.segments[4], r.segments[5]
    assert up.operator == down.operator == "Pour" and up.tilt_deg == 75.0 and down.tilt_deg == 0.0
    tilts, lips = [], []
    for p in r.points[up.start : up.end + 1]:
        T = arm.T_tcp(p.q_rad) @ T_tcp_obj
        axis = T[:3, 2]
        tilts.append(math.degrees(math.acos(max(-1.0, min(1.0, axis[2])))))
        top = T[:3, 3] + axis * kind.height_m / 2
        downhill = np.array([0.0, 0.0, -1.0]) + axis * axis[2]
        if np.linalg.norm(downhill) > 1e-6:
            lips.append(top + downhill / np.linalg.norm(downhill) * kind.opening_radius_m)
    assert len(tilts) == 76 and abs(tilts[0]) < 0.05 and abs(tilts[-1] - 75.0) < 0.05
    assert np.allclose(np.diff(tilts), 1.0, atol=0.02)
    lips_a = np.array(lips)
    centre = np.array(target.pose.position_m[:2])
    assert np.linalg.norm(lips_a[:, :2] - centre, axis=1).max() < 1e-3  # over the opening's centre
    assert np.ptp(lips_a[:, 2]) < 1e-3 and lips_a[:, 2].min() > target.pose.position_m[2] + target.height_m / 2
    assert r.points[down.end].q_rad == r.points[up.start].q_rad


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
    # the bar (untagged: picked up at its registered home), released where its MoveHolding ends,
    # hangs over the flask's opening
    bar = load_labware().stir_bar
    pick_bar = [s for s in r.segments if s.operator == "Pick" and s.object_id == STIR_BAR_ID and s.holding == ""][0]
    T_home = np.eye(4)
    T_home[:3, 3] = (*bar.home_m, bar.radius_m)
    T_tcp_bar = np.linalg.inv(arm.T_tcp(r.points[pick_bar.end].q_rad)) @ T_home
    assert np.linalg.norm(T_tcp_bar[:2, 3]) < 0.01  # the grasp really closes on the bar at its home
    carry = [s for s in r.segments if s.operator == "MoveHolding" and s.holding == STIR_BAR_ID][0]
    T_bar = arm.T_tcp(r.points[carry.end].q_rad) @ T_tcp_bar
    assert math.hypot(T_bar[0, 3] - T_flask[0, 3], T_bar[1, 3] - T_flask[1, 3]) <= flask.opening_radius_m
    assert T_bar[2, 3] > T_flask[2, 3] + flask.height_m / 2


def test_impossible_goal_fails_with_a_diagnostic() -> None:
    # a wall of boxes filling G12 leaves no room for the placement
    world, oid = walled_cell(5, "G12")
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


def test_move_onto_the_scale_rests_the_object_on_its_top() -> None:
    world, goal, tool = random_scene("move", 3)
    oid = goal.object_id  # type: ignore[union-attr]
    onto = MoveGoal(object_id=oid, cell=load_layout().equipment["scale"].cell)
    r = plan(PlanRequest(world=world, goal=onto, tool=tool, q_start_rad=Q_HOME, seed=3), CFG)
    assert isinstance(r, PlanReply), r
    scene = scene_from_request(world, onto, tool)
    arm = MjArm(tool)
    T_tcp_obj, _ = _grasp(r, arm, scene, oid)
    place = [s for s in r.segments if s.operator == "Place" and s.holding == oid][-1]
    T_obj = arm.T_tcp(r.points[place.end].q_rad) @ T_tcp_obj
    sc = load_layout().equipment["scale"]
    cx, cy = load_layout().grid.centre(sc.cell)
    o = object_by_id(scene, oid)
    assert abs(T_obj[0, 3] - cx) <= sc.size_m[0] / 2 and abs(T_obj[1, 3] - cy) <= sc.size_m[1] / 2
    assert abs(T_obj[2, 3] - (sc.size_m[2] + o.height_m / 2)) < 2e-3  # on the plate, not in it
    assert T_obj[2, 2] > math.cos(math.radians(5.0))


def test_park_ends_at_the_park_configuration() -> None:
    world, _, tool = random_scene("transfer", 2)
    r = plan(PlanRequest(world=world, goal=ParkGoal(), tool=tool, q_start_rad=Q_HOME, seed=0), CFG)
    assert isinstance(r, PlanReply), r
    assert [s.operator for s in r.segments] == ["MoveFree"]
    assert np.allclose(r.points[-1].q_rad, load_layout().park_q_rad, atol=1e-6)
    assert np.allclose(r.points[0].q_rad, Q_HOME, atol=1e-9)


def _start_by_a_box(tool: str, into_margin_m: float) -> tuple[tuple[float, ...], ObjectState]:
    """A start 0.1 rad of the shoulder from the park, leaning forward, and box_A in front (+x) of the
    wrist or tool sphere reaching furthest forward there (not a finger's corner point), its near
    face ``into_margin_m`` inside that sphere's inflated radius (clear of the exact sphere when less
    than INFLATE_M). The park lies behind, away from the box."""
    robot = RobotModel(tool, dtype=torch.float64)
    g = robot.spheres.group
    front = ((g >= G_WRIST1) & (g != G_TIP)).nonzero()[:, 0]

    def reach(q: tuple[float, ...]) -> tuple[float, int, torch.Tensor]:
        c = robot.centers(robot.frames(torch.tensor(q, dtype=torch.float64)))
        x = c[front, 0] + robot.radii[front]
        k = int(x.argmax())
        return float(x[k]), int(front[k]), c

    park = tuple(load_layout().park_q_rad)
    starts = [tuple(v + (d if j == 1 else 0.0) for j, v in enumerate(park)) for d in (0.1, -0.1)]
    q = max(starts, key=lambda s: reach(s)[0])
    _, i, c = reach(q)
    x, y, z = c[i].tolist()
    sx, _, h = load_labware().kinds["box"].size_m
    box = labware_object("box_A", x + float(robot.radii[i]) - into_margin_m + sx / 2, y, 0.0, False, z0=z - h / 2)
    return q, msgspec.structs.replace(box, inflate_m=0.0)


def test_a_start_inside_the_robots_own_margin_can_still_leave() -> None:
    """The start reaches 2 mm into the 5 mm margin of an obstacle (exactly clear of it): the park is
    planned out of there; 2 mm beyond the margin (in contact) it is refused."""
    tool = "two_finger"
    for into, ok in ((0.002, True), (INFLATE_M + 0.002, False)):
        q, box = _start_by_a_box(tool, into)
        r = plan(PlanRequest(world=world_state((box,), tool), goal=ParkGoal(), tool=tool, q_start_rad=q, seed=0), CFG)
        if ok:
            assert isinstance(r, PlanReply), r
            assert np.allclose(r.points[-1].q_rad, load_layout().park_q_rad, atol=1e-6)
        else:
            assert isinstance(r, Error) and "robot_world" in r.message, r


def _boxes_5_mm_apart() -> tuple[ObjectState, ObjectState]:
    x, y = load_layout().grid.centre("G2")
    a = labware_object("box_A", x, y, 0.0, False)
    b = labware_object("box_B", x, y + 0.12 + 0.005, 0.0, False)  # 0.12 m boxes, 5 mm apart
    return (msgspec.structs.replace(a, inflate_m=0.0, is_target=True),
            msgspec.structs.replace(b, inflate_m=0.01))


def test_an_object_picked_from_inside_a_neighbours_margin_is_planned_around_its_exact_shape() -> None:
    a, b = _boxes_5_mm_apart()
    world = world_state((a, b), "suction")
    goal = MoveGoal(object_id="box_A", cell="G12")
    scene = scene_from_request(world, goal, "suction")
    pb = build_problem(scene, goal, "suction", 8, seed=0, dtype=torch.float32)
    exact, near = exact_around_held(scene, pb)
    assert near == ("box_B",)  # box_A stands 5 mm from box_B, inside its 10 mm margin
    assert object_by_id(exact, "box_B").inflate_m == 0.0 and object_by_id(scene, "box_B").inflate_m == 0.01
    # a neighbour 30 mm away keeps its margin
    far = msgspec.structs.replace(b, pose=msgspec.structs.replace(
        b.pose, position_m=(b.pose.position_m[0], b.pose.position_m[1] + 0.025, b.pose.position_m[2])))
    scene2 = scene_from_request(world_state((a, far), "suction"), goal, "suction")
    assert exact_around_held(scene2, build_problem(scene2, goal, "suction", 8, seed=0, dtype=torch.float32))[1] == ()


def test_the_pick_of_a_box_beside_another_is_planned() -> None:
    a, b = _boxes_5_mm_apart()
    r = plan(PlanRequest(world=world_state((a, b), "suction"), goal=MoveGoal(object_id="box_A", cell="G12"),
                         tool="suction", q_start_rad=Q_HOME, seed=0), CFG)
    assert isinstance(r, PlanReply), r
