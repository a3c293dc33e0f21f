"""Arm-only skeletons: the tool rack's dock (MoveFree to the pre-dock pose, then a straight descent
onto the coupling face) and retreat (a straight ascent back to the pre-dock pose), and park.

Frames: a rack slot's position (``models/lab_layout.json`` ``tool_rack.slots``) is where the
tool's coupling face sits; a tool hangs with its +z pointing down (the sim welds it at
quaternion (0, 1, 0, 0), a half turn about x), and it couples when the flange frame is within
5 mm and 3 deg of that face, so the docked flange pose is ``T_base_flange = [Rx(pi) | slot]``
and the pre-dock pose is the same ``PREDOCK_M`` higher.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from models import TOOL_NAMES, load_layout
from schemas.planner import PREDOCK_M, ParkGoal, RackGoal
from services.planner.kinematics import ArmKinematics, tcp_offset_of
from services.planner.problem import Dynamic, Problem, SegmentSpec
from services.planner.se3 import make_T, rotation_angle, trans
from services.planner.world import RACK_SUFFIX, pose_to_T

# a start pose this close to the coupling face counts as docked: the sim couples within it
START_TOL_M = 0.005
START_TOL_DEG = 3.0
R_FACE_DOWN = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))  # Rx(pi): flange z points down


def T_base_face(tool: str, dtype: torch.dtype = torch.float64, device: torch.device | str = "cpu") -> Tensor:
    """(4, 4) pose of ``tool``'s coupling face in its rack slot (= the docked flange pose).
    Raises ValueError listing the slots."""
    if tool not in TOOL_NAMES:
        raise ValueError(f"unknown rack slot {tool!r}; slots: {', '.join(TOOL_NAMES)}")
    p = torch.tensor(load_layout().rack_slot(tool), dtype=dtype, device=device)
    return make_T(torch.tensor(R_FACE_DOWN, dtype=dtype, device=device), p)


def dock_error(T_base_flange: Tensor, tool: str) -> tuple[float, float]:
    """Distance (m) and rotation angle (deg) between a flange pose (4, 4) and ``tool``'s coupling
    face: the two numbers the sim's coupling test compares with 5 mm and 3 deg."""
    F = T_base_face(tool)
    T = T_base_flange.double().cpu()
    dist = float(torch.linalg.norm(T[:3, 3] - F[:3, 3]))
    return dist, math.degrees(float(rotation_angle(T[:3, :3], F[:3, :3])))


def build_rack(pb: Problem, goal: RackGoal) -> None:
    """Keyframes and segments of a RackGoal; the TCP targets carry the mounted tool's offset.
    Raises ValueError for an unknown slot."""
    dt, dv = pb.dtype, pb.device
    T_face = T_base_face(goal.tool, dt, dv)
    T_pre = trans(torch.tensor([0.0, 0.0, PREDOCK_M], dtype=dt, device=dv)) @ T_face
    T_ft = trans(torch.tensor([0.0, 0.0, tcp_offset_of(pb.tool or None)], dtype=dt, device=dv))
    key = f"rack:{goal.tool}:"
    # no continuous parameter: the slot fixes both poses and only the IK branch and the
    # approach's via vary; this zero entry carries the particle count
    pb.params["fixed:" + key + "slot"] = torch.zeros(pb.B, dtype=dt, device=dv)
    slot_id = goal.tool + RACK_SUFFIX
    in_slot = [o for o in pb.world.objects if o.id == slot_id]  # absent when that tool is mounted
    absent = frozenset({slot_id}) if in_slot else frozenset()
    if in_slot:
        # the tool in the target slot is an obstacle on the way to the pre-dock pose and is
        # not one at the coupling face (the flange meets it there, or leaves it there)
        pb.moved.add(slot_id)
    # The neighbouring hanging tools: their bounding cylinders are coarse (open fingers all round),
    # and on the straight vertical line in and out of a slot, at the slot's orientation, the
    # mounted tool passes within their radius by design (the tool spheres overshoot its housing and
    # fingers by 1-2 cm). The arm keeps clear of them; the tool is checked against the sim's exact
    # geometry (test_rack.py: a whole tool-change cycle with no contact).
    neighbours = [o for o in pb.world.objects if o.id.endswith(RACK_SUFFIX) and o.id != slot_id]
    pb.moved.update(o.id for o in neighbours)
    beside = [Dynamic(o, pb.const(pose_to_T(o.pose, dt, dv))) for o in neighbours]
    if goal.action == "dock":
        start = pb.last()
        k_pre = pb.add_keyframe(key + "predock", pb.const(T_pre @ T_ft))
        k_dock = pb.add_keyframe(key + "dock", pb.const(T_face @ T_ft))
        dyn = [Dynamic(o, pb.const(pose_to_T(o.pose, dt, dv))) for o in in_slot]
        pb.segments.append(SegmentSpec("MoveFree", start, k_pre, None, False, 1, dyn + beside))
        pb.segments.append(
            SegmentSpec("Dock", k_pre, k_dock, None, False, 0, [], goal.tool, cartesian=True, absent=absent,
                        reach=beside, reach_tool=True)
        )
    elif goal.action == "retreat":
        pb.seed_from_start = True
        start = pb.last()
        k_pre = pb.add_keyframe(key + "predock", pb.const(T_pre @ T_ft))
        pb.segments.append(
            SegmentSpec("Retreat", start, k_pre, None, False, 0, [], goal.tool, cartesian=True, absent=absent,
                        reach=beside, reach_tool=True)
        )
    else:
        raise ValueError(f"unknown rack action {goal.action!r}; actions: dock, retreat")


def build_park(pb: Problem, goal: ParkGoal) -> None:
    """MoveFree to the park configuration: its TCP pose, on the IK branch of the configuration itself."""
    q = torch.tensor(load_layout().park_q_rad, dtype=pb.dtype, device=pb.device)
    kin = ArmKinematics.for_tool(pb.tool or None, dtype=pb.dtype, device=pb.device)
    pb.params["fixed:park"] = torch.zeros(pb.B, dtype=pb.dtype, device=pb.device)  # carries the particle count
    pb.seed_near = q
    start = pb.last()
    k = pb.add_keyframe("park", pb.const(kin.tcp_pose(q)))
    pb.segments.append(SegmentSpec("MoveFree", start, k, None, False, 1, []))
