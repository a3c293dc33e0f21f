"""Touch-gated grasp, transport spill against the 5° rule, pouring onto the scale, the stir bar."""

import math

import numpy as np
import pytest

from models import load_layout
from schemas.sim import JointTrajectory, WristVelocity
from services.sim.kinematics import solve_flange
from services.sim.lab import Lab, SimError
from tests.sim.sim_scripted import R_SIDE, lift_tcp, move, pick_tool, place_tool, side_grasp, top_approach


@pytest.fixture(scope="module")
def lab() -> Lab:
    return Lab()


def _teleport(lab: Lab, obj: str, xyz: tuple[float, float, float]) -> None:
    j = lab.m.joint(f"{obj}_free").id
    a, v = lab.m.jnt_qposadr[j], lab.m.jnt_dofadr[j]
    lab.d.qpos[a : a + 7] = (*xyz, 1, 0, 0, 0)
    lab.d.qvel[v : v + 6] = 0


def test_grasp_engages_only_on_touch_and_carries(lab: Lab) -> None:
    lab.reset(None)
    pick_tool(lab, "two_finger")
    lab.gripper("close")  # closing on nothing holds nothing
    lab.run_for(0.5)
    assert lab.held is None
    assert lab.tool_state().opening_m < 0.01
    lab.gripper("open")
    lab.run_for(0.5)
    start = np.array(lab.poses(("beaker_A",)).objects[0].T_base_obj.position_m)
    side_grasp(lab, "beaker_A")
    assert lab.held == "beaker_A"
    # The fingers stopped on the beaker's wall: opening = its diameter.
    assert lab.tool_state().opening_m == pytest.approx(2 * lab._spec["beaker_A"].radius_m, abs=0.002)
    end = np.array(lab.poses(("beaker_A",)).objects[0].T_base_obj.position_m)
    np.testing.assert_allclose(end - start, [0, 0, 0.15], atol=0.003)
    lab.gripper("open")
    lab.run_for(1.0)
    assert lab.held is None
    assert lab.poses(("beaker_A",)).objects[0].T_base_obj.position_m[2] < 0.05  # fell back to the table


def _carry_tilted(lab: Lab, tilt_deg: float) -> float:
    """Grasp beaker_A, tilt it by ``tilt_deg`` with j6, carry it 0.15 m along +y; returns ml spilled."""
    lab.reset(None)
    pick_tool(lab, "two_finger")
    q = side_grasp(lab, "beaker_A")
    q_tilt = q.copy()
    q_tilt[5] += math.radians(tilt_deg)  # j6 turns about the approach axis (world x): a pure tilt
    move(lab, q_tilt, 1.0)
    b = lab._body["beaker_A"]
    assert math.degrees(math.acos(lab.d.xmat[b][8])) == pytest.approx(tilt_deg, abs=0.5)
    before = lab.liquid.spilled_by.get("beaker_A", 0.0)
    tcp = lab.tcp_pose()[0]
    flange_R = lab.d.site_xmat[lab._flange].reshape(3, 3).copy()
    q_far = solve_flange(lab.m, q_tilt, tcp - flange_R[:, 2] * 0.150 + [0, 0.15, 0], flange_R)
    move(lab, q_far, 1.5)
    return lab.liquid.spilled_by.get("beaker_A", 0.0) - before


def test_carry_tilted_30_deg_spills() -> None:
    lab = Lab()
    m0 = lab.liquid.total_mass_g
    spilled = _carry_tilted(lab, 30.0)
    assert spilled > 5.0
    assert lab.contents().spilled_ml == pytest.approx(spilled)
    assert abs(lab.liquid.total_mass_g - m0) < 1e-6


def test_carry_within_5_deg_spills_nothing() -> None:
    lab = Lab()
    assert _carry_tilted(lab, 4.0) == 0.0
    assert lab.liquid.contents["beaker_A"].volume_ml == pytest.approx(100.0, abs=1e-12)


def test_pour_onto_scale_conserves_mass_and_the_scale_sees_it(lab: Lab) -> None:
    lab.reset(None)
    sx, sy = load_layout().grid.centre(load_layout().equipment["scale"].cell)
    _teleport(lab, "beaker_B", (sx, sy, 0.035 + 0.0425 + 1e-4))
    lab.liquid.contents["beaker_B"].take(1e9)
    lab._update_masses()
    pick_tool(lab, "two_finger")
    side_grasp(lab, "beaker_A")
    # +j6 tilts the beaker toward -y; its lip then sits ~0.05 m to -y of its centre for 40-80°.
    q = np.array(lab.joint_states().position_rad)
    q_over = solve_flange(lab.m, q, np.array([sx, sy + 0.05, 0.20]) - [0.150, 0, 0], R_SIDE)
    move(lab, q_over, 2.0)
    lab.run_for(1.5)
    m0, s0 = lab.liquid.total_mass_g, lab.scale_raw().mass_g
    assert s0 == pytest.approx(80.0, abs=0.05)
    t0 = lab.d.time
    while lab.scale_raw().mass_g - s0 < 15.0 and lab.d.time - t0 < 20.0:
        lab.wrist_velocity(WristVelocity(joint="j6", velocity_rad_s=0.3, duration_s=0.05))
        lab.run_for(0.05)
    lab.wrist_velocity(WristVelocity(joint="j6", velocity_rad_s=-1.0, duration_s=2.0))
    lab.run_for(4.0)
    poured_g = lab.liquid.contents["beaker_B"].mass_g
    assert poured_g > 15.0
    assert abs(lab.liquid.total_mass_g - m0) < 1e-6
    assert lab.contents().spilled_ml == 0.0
    assert lab.liquid.contents["beaker_A"].mass_g + poured_g == pytest.approx(100 * 0.997, abs=1e-9)
    assert abs(lab.scale_raw().mass_g - s0 - poured_g) < 0.05


def test_stir_bar_counts_only_inside_the_vessel_on_the_plate(lab: Lab) -> None:
    lab.reset(None)
    x, y = load_layout().grid.centre(load_layout().equipment["stirrer"].cell)
    _teleport(lab, "flask_B", (x, y, 0.06 + 0.06 + 1e-4))
    lab.set_hotplate(None, 400.0)
    lab.run_for(3.0)
    assert lab.vessel_on_plate() == "flask_B" and lab.hotplate.rpm > 340  # 400 (1 - e^-2)
    assert not lab.stirring() and not lab.hotplate_raw().stirring
    # Dropped over the opening, the bar passes the flask's solid stand-in and comes to rest inside it.
    _teleport(lab, "stir_bar", (x, y, 0.20))
    lab.run_for(1.0)
    assert lab.bar_in == "flask_B"
    assert lab.hotplate_raw().stirring
    assert lab.poses(("stir_bar",)).objects[0].T_base_obj.position_m[2] < 0.07


def test_suction_lifts_a_box_only_with_vacuum_on(lab: Lab) -> None:
    lab.reset(None)
    pick_tool(lab, "suction")
    box = np.array(lab.poses(("box_A",)).objects[0].T_base_obj.position_m)
    top = box + [0, 0, lab._spec["box_A"].size_m[2] / 2 - 0.001]  # cup pressed 1 mm into the lid
    q_at = top_approach(lab, top, "suction")
    lab.run_for(0.3)
    assert lab.held is None  # touching, but no vacuum
    lab.suction(True)
    lab.run_for(0.2)
    assert lab.held == "box_A"
    lift_tcp(lab, q_at, 0.10)
    assert lab.poses(("box_A",)).objects[0].T_base_obj.position_m[2] > box[2] + 0.05
    lab.suction(False)
    lab.run_for(1.0)
    assert lab.held is None
    assert lab.poses(("box_A",)).objects[0].T_base_obj.position_m[2] < box[2] + 0.005  # dropped back
    with pytest.raises(SimError):
        lab.gripper("close")  # the suction cup has no fingers


def test_three_finger_top_grasp_and_tool_swap(lab: Lab) -> None:
    lab.reset(None)
    pick_tool(lab, "two_finger")
    place_tool(lab, "two_finger")
    pick_tool(lab, "three_finger")
    beaker = np.array(lab.poses(("beaker_B",)).objects[0].T_base_obj.position_m)
    q_at = top_approach(lab, beaker + [0, 0, 0.02], "three_finger")
    lab.gripper("close")
    lab.run_for(0.5)
    assert lab.held == "beaker_B"
    # Three pads stopped on the wall: mean pad distance from the axis = the beaker's radius.
    assert lab.tool_state().opening_m == pytest.approx(2 * lab._spec["beaker_B"].radius_m, abs=0.003)
    lift_tcp(lab, q_at, 0.10)
    assert lab.poses(("beaker_B",)).objects[0].T_base_obj.position_m[2] > beaker[2] + 0.09
    assert lab.grasp_force_n() < 5.0


def test_held_vessel_driven_into_the_table_slips_out(lab: Lab) -> None:
    lab.reset(None)
    pick_tool(lab, "three_finger")
    beaker = np.array(lab.poses(("beaker_B",)).objects[0].T_base_obj.position_m)
    q_at = top_approach(lab, beaker + [0, 0, 0.02], "three_finger")
    lab.gripper("close")
    lab.run_for(0.5)
    assert lab.held == "beaker_B"
    p, R = lab.d.site_xpos[lab._flange].copy(), lab.d.site_xmat[lab._flange].reshape(3, 3).copy()
    q_down = solve_flange(lab.m, q_at, p - [0, 0, 0.05], R)  # 5 cm into the table
    q0 = np.array(lab.joint_states().position_rad)
    res = lab.run_trajectory(JointTrajectory(t_s=(0.0, 1.0), q_rad=(tuple(q0), tuple(q_down))))
    assert lab.held is None and lab.slipped == ["beaker_B"]
    # the motion's outcome names the slip; the pads still against the beaker are not a contact
    assert res.slipped == ("beaker_B",)
    assert not [c for c in res.contacts if c.other == "beaker_B"], res.contacts
    assert lab.poses(("beaker_B",)).objects[0].T_base_obj.position_m[2] == pytest.approx(beaker[2], abs=0.003)
