"""The python-fcl check rejects a trajectory that passes through an obstacle and accepts a clear one."""

from __future__ import annotations

import numpy as np
import torch

from schemas.base import Pose
from services.planner.ik import ik_all
from services.planner.robot import RobotModel
from services.planner.scenes import Q_HOME
from services.planner.verify import Waypoint, first_collision
from services.planner.world import Body, Scene

torch.set_num_threads(1)


def _path(robot: RobotModel) -> list[np.ndarray]:
    """A joint-linear sweep from Q_HOME to a pose 0.25 m to the left, both with the TCP pointing down."""
    kin = robot.kin
    q0 = torch.tensor(Q_HOME, dtype=kin.dtype)
    T = kin.tcp_pose(q0).clone()
    T[1, 3] += 0.25
    qs, valid = ik_all(kin, T)
    d = torch.where(valid, (qs - q0).abs().sum(-1), torch.full((8,), 1e9))
    q1 = qs[int(d.argmin())]
    return [(q0 + (q1 - q0) * t).double().numpy() for t in np.linspace(0, 1, 30)]


def _box(oid: str, p: np.ndarray) -> Body:
    return Body(
        id=oid,
        kind="box",
        primitive="box",
        size_m=(0.06, 0.06, 0.06),
        pose=Pose(position_m=(float(p[0]), float(p[1]), float(p[2]))),
    )


def test_fcl_rejects_a_path_through_an_obstacle() -> None:
    robot = RobotModel("three_finger")
    qs = _path(robot)
    mid = robot.kin.flange_pose(torch.tensor(qs[15], dtype=robot.kin.dtype))[:3, 3].double().numpy()
    blocked = Scene(objects=(_box("box_A", mid),))
    hit = first_collision(robot, blocked, [Waypoint(q, None, {}) for q in qs])
    assert hit is not None and "box_A" in hit
    i = int(hit.split(":")[0].split()[1])
    assert 5 <= i <= 15  # it is first hit on the way to the middle, not at the start
    # the same box 0.5 m behind the arm's base leaves the path free
    clear = Scene(objects=(_box("box_A", np.array([-0.3, -0.6, 0.03])),))
    assert first_collision(robot, clear, [Waypoint(q, None, {}) for q in qs]) is None


def test_fcl_checks_the_held_object() -> None:
    robot = RobotModel("three_finger")
    qs = _path(robot)
    # a vessel hanging 0.2 m below the TCP sweeps through a box that the robot itself clears
    T_tcp_obj = np.eye(4)
    T_tcp_obj[2, 3] = 0.2
    vessel = Body(
        id="beaker_A",
        kind="beaker",
        primitive="cylinder",
        radius_m=0.03,
        height_m=0.08,
        pose=Pose(position_m=(0.0, 0.0, 0.0)),
    )
    T_mid = robot.kin.tcp_pose(torch.tensor(qs[15], dtype=robot.kin.dtype)).double().numpy() @ T_tcp_obj
    world = Scene(objects=(vessel, _box("box_B", T_mid[:3, 3])))
    free = first_collision(robot, world, [Waypoint(q, None, {"beaker_A": _far()}) for q in qs])
    assert free is None
    held = first_collision(robot, world, [Waypoint(q, (vessel, T_tcp_obj), {}) for q in qs])
    assert held is not None and "beaker_A" in held and "box_B" in held


def _far() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (-0.3, 0.6, 0.04)
    return T
