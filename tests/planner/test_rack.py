"""Tool-rack goals: the coupling-face convention against the sim, the straight vertical descent and
ascent through MuJoCo's FK, a full release/couple cycle run in the sim, and the typed refusals."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch

from models import TOOL_NAMES, load_layout
from schemas.base import Error
from schemas.planner import PREDOCK_M, MoveGoal, PlanReply, PlanRequest, RackGoal
from schemas.sim import JointTrajectory
from services.planner.ik import ik_all
from services.planner.kinematics import ArmKinematics
from services.planner.optimizer import OptimizerCfg
from services.planner.planner import CARTESIAN_SPEED_M_S, plan
from services.planner.rack import T_base_face
from services.planner.robot import RobotModel
from services.planner.scenes import Q_HOME, random_scene
from services.planner.verify import Waypoint, first_collision
from services.planner.world import RACK_SUFFIX, hanging_tool, scene_from_request
from services.sim.lab import Lab
from tests.planner.mj import MjArm

torch.set_num_threads(1)
CFG = replace(OptimizerCfg(), particles=64, max_steps=60)
WORLD = random_scene("move", 3)[0]


def _plan(goal: RackGoal, tool: str, q0: tuple[float, ...]) -> PlanReply:
    r = plan(PlanRequest(world=WORLD, goal=goal, tool=tool, q_start_rad=q0, seed=0), CFG)  # type: ignore[arg-type]
    assert isinstance(r, PlanReply), r
    return r


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


@pytest.fixture(scope="module")
def lab() -> Lab:
    return Lab()


def test_coupling_face_is_the_sims_tool_frame_in_the_rack(lab: Lab) -> None:
    for tool in TOOL_NAMES:
        F = T_base_face(tool).numpy()
        b = lab._tool_body[tool]
        assert np.linalg.norm(lab.d.xpos[b] - F[:3, 3]) < 1e-4  # the rack weld sags ~0.03 mm
        assert _angle_deg(lab.d.xmat[b].reshape(3, 3), F[:3, :3]) < 0.01
        assert F[2, 2] == -1.0  # the face points down: the flange docks from above


def test_hanging_tool_obstacles_contain_every_geom_of_the_sims_tools(lab: Lab) -> None:
    m, d = lab.m, lab.d
    for tool in TOOL_NAMES:
        cyl = hanging_tool(tool)
        c = np.array(cyl.pose.position_m)
        root = lab._tool_body[tool]
        n = 0
        for g in range(m.ngeom):
            a = int(m.geom_bodyid[g])
            while a not in (0, root):
                a = int(m.body_parentid[a])
            if a != root:
                continue
            R, p, s = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g]
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                pts = np.array([p + R @ (s * np.array([i, j, k])) for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
            else:  # the tools' cylinders stand along the tool axis
                assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER and abs(abs(R[2, 2]) - 1) < 1e-9
                ring = np.array([[math.cos(t), math.sin(t), 0.0] for t in np.linspace(0, 2 * math.pi, 73)])
                pts = np.concatenate([p + s[0] * ring + [0, 0, dz] for dz in (-s[1], s[1])])
            n += 1
            assert np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]).max() <= cyl.radius_m + 1e-4, (tool, m.geom(g).name)
            assert pts[:, 2].min() >= c[2] - cyl.height_m / 2 - 1e-4 and pts[:, 2].max() <= c[2] + cyl.height_m / 2 + 1e-4
        assert n >= 2


def test_dock_descends_straight_onto_the_coupling_face() -> None:
    r = _plan(RackGoal(tool="suction", action="dock"), "", Q_HOME)
    assert [s.operator for s in r.segments] == ["MoveFree", "Dock"]
    assert r.segments[1].object_id == "suction"
    arm = MjArm("")
    x, y, z = load_layout().rack_slot("suction")
    down = np.diag([1.0, -1.0, -1.0])
    dock = r.segments[1]
    zs = []
    for p in r.points[dock.start : dock.end + 1]:
        T = arm.T_flange(p.q_rad)
        assert math.hypot(T[0, 3] - x, T[1, 3] - y) < 5e-4  # vertical: xy stays on the slot
        assert _angle_deg(T[:3, :3], down) < 0.05  # pointing straight down all the way
        zs.append(T[2, 3])
    assert zs[0] == pytest.approx(z + PREDOCK_M, abs=1e-6) and zs[-1] == pytest.approx(z, abs=1e-6)
    assert all(b < a for a, b in zip(zs[:-1], zs[1:], strict=True))  # monotone descent
    assert len(zs) >= PREDOCK_M / 0.005  # sampled at least every 5 mm
    dur = r.points[dock.end].t_s - r.points[dock.start].t_s
    assert dur >= PREDOCK_M / CARTESIAN_SPEED_M_S - 1e-6  # the docking speed limit


def test_a_tool_change_cycle_runs_in_the_sim(lab: Lab) -> None:
    """Dock bare onto two_finger, couple, retreat with it; dock it back, release, retreat bare."""
    lab.reset(None)

    def run(r: PlanReply) -> None:
        res = lab.run_trajectory(JointTrajectory(t_s=tuple(p.t_s for p in r.points), q_rad=tuple(p.q_rad for p in r.points)))
        assert res.final_error_rad < 1e-3
        assert res.contacts == (), res.contacts  # the sim's exact geometry: nothing touched

    def q() -> tuple[float, ...]:
        return tuple(float(v) for v in lab.d.qpos[lab._arm_qadr])

    tool = "two_finger"
    run(_plan(RackGoal(tool=tool, action="dock"), "", q()))
    dist, ang = lab._dock_error(tool)
    assert dist < 1e-3 and ang < 0.5  # well inside the sim's 5 mm / 3 deg coupling window
    assert lab.tool("couple", tool) == tool
    up = _plan(RackGoal(tool=tool, action="retreat"), tool, q())
    assert [s.operator for s in up.segments] == ["Retreat"]
    run(up)
    x, y, z = load_layout().rack_slot(tool)
    assert np.linalg.norm(lab.d.xpos[lab._tool_body[tool]] - (x, y, z + PREDOCK_M)) < 2e-3  # lifted straight out
    run(_plan(RackGoal(tool=tool, action="dock"), tool, q()))
    assert lab.tool("release", tool) is None
    run(_plan(RackGoal(tool=tool, action="retreat"), "", q()))
    assert np.linalg.norm(lab.d.xpos[lab._tool_body[tool]] - (x, y, z)) < 1e-3  # left in its slot


def test_retreat_ascends_straight_back_to_the_predock_pose() -> None:
    # start docked 3 mm / ~1 deg off the face (inside the coupling window), as after a real dock
    kin = ArmKinematics.for_tool("three_finger", dtype=torch.float64)
    q_dock = torch.tensor(_plan(RackGoal(tool="three_finger", action="dock"), "three_finger", Q_HOME).points[-1].q_rad)
    Tt = kin.tcp_pose(q_dock.double())
    Tt[:3, 3] += torch.tensor([0.003, 0.0, 0.0], dtype=torch.float64)
    c, s = math.cos(0.015), math.sin(0.015)
    Tt[:3, :3] = Tt[:3, :3] @ torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=torch.float64)
    qs, ok = ik_all(kin, Tt)
    d = torch.where(ok, (qs - q_dock.double()).abs().sum(-1), torch.full((8,), math.inf, dtype=torch.float64))
    q0 = tuple(float(v) for v in qs[int(d.argmin())])
    r = _plan(RackGoal(tool="three_finger", action="retreat"), "three_finger", q0)
    arm = MjArm("three_finger")
    x, y, z = load_layout().rack_slot("three_finger")
    Ts = [arm.T_flange(p.q_rad) for p in r.points]
    zs = [T[2, 3] for T in Ts]
    x0, y0 = Ts[0][0, 3], Ts[0][1, 3]
    assert math.hypot(x0 - x - 0.003, y0 - y) < 1e-6
    for k, T in enumerate(Ts):
        # on the straight line from the actual start to the nominal pre-dock pose
        f = (T[2, 3] - z) / PREDOCK_M
        assert math.hypot(T[0, 3] - (x0 + f * (x - x0)), T[1, 3] - (y0 + f * (y - y0))) < 1e-4, k
    assert _angle_deg(Ts[-1][:3, :3], np.diag([1.0, -1.0, -1.0])) < 1e-3
    assert zs[0] == pytest.approx(z, abs=1e-6) and zs[-1] == pytest.approx(z + PREDOCK_M, abs=1e-6)
    assert all(b > a for a, b in zip(zs[:-1], zs[1:], strict=True))


def test_retreat_that_does_not_start_docked_is_refused() -> None:
    r = plan(PlanRequest(world=WORLD, goal=RackGoal(tool="suction", action="retreat"), tool="", q_start_rad=Q_HOME), CFG)
    assert isinstance(r, Error) and r.code == "invalid_request" and r.field == "q_start_rad"
    assert "mm" in r.message and "suction" in r.message


def test_bare_flange_only_for_rack_goals_and_unknown_slot() -> None:
    r = plan(PlanRequest(world=WORLD, goal=MoveGoal(object_id="beaker_A", cell="G1"), tool="", q_start_rad=Q_HOME), CFG)
    assert isinstance(r, Error) and r.code == "invalid_request" and r.field == "tool"
    r2 = plan(PlanRequest(world=WORLD, goal=RackGoal(tool="spatula", action="dock"), tool="", q_start_rad=Q_HOME), CFG)
    assert isinstance(r2, Error) and r2.code == "infeasible" and "spatula" in r2.message and "suction" in r2.message


def test_hanging_tools_are_obstacles_except_where_the_flange_couples() -> None:
    """The bare flange on the suction coupling face overlaps the suction tool: fcl flags it while
    the tool counts as present and accepts it once the Dock marks it absent."""
    scene = scene_from_request(WORLD, RackGoal(tool="suction", action="dock"), "")
    assert {o.id for o in scene.objects if o.id.endswith(RACK_SUFFIX)} == {t + RACK_SUFFIX for t in TOOL_NAMES}
    robot = RobotModel("")
    q = np.array(_plan(RackGoal(tool="suction", action="dock"), "", Q_HOME).points[-1].q_rad)
    hit = first_collision(robot, scene, [Waypoint(q, None, {})])
    assert hit is not None and "suction" + RACK_SUFFIX in hit
    assert first_collision(robot, scene, [Waypoint(q, None, {}, frozenset({"suction" + RACK_SUFFIX}))]) is None
    mounted = scene_from_request(WORLD, RackGoal(tool="suction", action="dock"), "suction")
    assert "suction" + RACK_SUFFIX not in {o.id for o in mounted.objects}  # a mounted tool is not in the rack
