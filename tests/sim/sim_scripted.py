"""Scripted arm motions for the sim tests: tool pick-up, side grasp of a vessel, moves; and a test's
hand that stands an object somewhere (on the scale)."""

from __future__ import annotations

import mujoco
import numpy as np

from models import load_labware, load_layout
from schemas.sim import JointTrajectory, TrajectoryResult
from services.sim.kinematics import down_rotation, solve_flange
from services.sim.lab import Lab
from services.sim.placement import HOME_Q

# Side grasp from the arm's side: tool z (approach) = world +x, fingers close along world y.
R_SIDE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
TOWARD_RACK_Q = np.array([1.5, -1.2, -1.9, -1.5, 1.57, 0.0])


def move(lab: Lab, q: np.ndarray, duration_s: float = 1.5) -> TrajectoryResult:
    q0 = np.array(lab.joint_states().position_rad)
    res = lab.run_trajectory(JointTrajectory(t_s=(0.0, duration_s), q_rad=(tuple(q0), tuple(q))))
    assert res.final_error_rad < 3e-3, res
    return res


def pick_tool(lab: Lab, tool: str) -> tuple[np.ndarray, np.ndarray]:
    """Dock over ``tool``'s slot, couple it and lift 0.12 m; returns (q_above, q_dock)."""
    slot = np.array(load_layout().rack_slot(tool))
    R = down_rotation(0.0)
    q_above = solve_flange(lab.m, TOWARD_RACK_Q, slot + [0, 0, 0.12], R)
    q_dock = solve_flange(lab.m, q_above, slot, R)
    move(lab, q_above)
    move(lab, q_dock, 1.0)
    assert lab.tool("couple", tool) == tool
    move(lab, q_above, 1.0)
    return q_above, q_dock


def side_grasp(lab: Lab, obj: str, lift_m: float = 0.15) -> np.ndarray:
    """With the 2-finger gripper mounted: approach ``obj`` from -x, close, lift; returns q after the lift."""
    c = np.array(lab.poses((obj,)).objects[0].T_base_obj.position_m)
    tcp = lab._tcp_offset["two_finger"]
    q0 = np.array(lab.joint_states().position_rad)
    q_pre = solve_flange(lab.m, q0, c - [tcp + 0.10, 0, -0.05], R_SIDE)
    q_grasp = solve_flange(lab.m, q_pre, c - [tcp, 0, 0], R_SIDE)
    move(lab, q_pre, 2.0)
    move(lab, q_grasp, 1.5)
    lab.gripper("close")
    lab.run_for(0.5)
    q_lift = solve_flange(lab.m, q_grasp, c - [tcp, 0, -lift_m], R_SIDE)
    move(lab, q_lift, 1.5)
    return q_lift


def place_tool(lab: Lab, tool: str) -> None:
    """Return the mounted ``tool`` to its slot and release it."""
    slot = np.array(load_layout().rack_slot(tool))
    R = down_rotation(0.0)
    q_above = solve_flange(lab.m, TOWARD_RACK_Q, slot + [0, 0, 0.12], R)
    move(lab, q_above)
    move(lab, solve_flange(lab.m, q_above, slot, R), 1.0)
    assert lab.tool("release", tool) is None
    move(lab, q_above, 1.0)


def top_approach(lab: Lab, tcp_m: np.ndarray, tool: str) -> np.ndarray:
    """Bring the TCP of ``tool`` (pointing down) 0.08 m above ``tcp_m``, then down onto it; returns q."""
    R = down_rotation(0.0)
    off = np.array([0.0, 0.0, lab._tcp_offset[tool]])
    q_pre = solve_flange(lab.m, np.array(HOME_Q), tcp_m + off + [0, 0, 0.08], R)
    q_at = solve_flange(lab.m, q_pre, tcp_m + off, R)
    move(lab, q_pre, 2.0)
    move(lab, q_at, 1.5)
    return q_at


def lift_tcp(lab: Lab, q: np.ndarray, dz_m: float, duration_s: float = 1.0) -> np.ndarray:
    """Move the flange straight up by ``dz_m`` keeping its orientation; returns the new q."""
    p, R = lab.d.site_xpos[lab._flange].copy(), lab.d.site_xmat[lab._flange].reshape(3, 3).copy()
    q_up = solve_flange(lab.m, q, p + [0, 0, dz_m], R)
    move(lab, q_up, duration_s)
    return q_up


def stand(lab: Lab, obj: str, x: float, y: float, support_top_m: float) -> None:
    """Put ``obj`` upright at (x, y) on a support whose top is at ``support_top_m`` (a test's hand)."""
    m, d = lab.m, lab.d
    a = m.jnt_qposadr[m.joint(f"{obj}_free").id]
    v = m.jnt_dofadr[m.joint(f"{obj}_free").id]
    d.qpos[a : a + 7] = (x, y, support_top_m + load_labware().kinds[obj.rsplit("_", 1)[0]].height_m / 2, 1, 0, 0, 0)
    d.qvel[v : v + 6] = 0
    mujoco.mj_forward(m, d)


def on_scale(lab: Lab, obj: str) -> None:
    layout = load_layout()
    sc = layout.equipment["scale"]
    stand(lab, obj, *layout.grid.centre(sc.cell), sc.size_m[2])
    lab.run_for(1.5)  # the scale settles (0.1 s tau, 0.5 s average)
    assert lab.vessel_on_scale() == obj
