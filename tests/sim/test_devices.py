"""The executive's device stand-ins in the Lab core: the dosing pump over the scale, the drain, the
declared inventory; and the arm's stop, wrist refusal and unexpected-contact report."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from models import load_labware, load_reagents
from schemas.sim import JointTrajectory, WristVelocity
from services.sim.kinematics import down_rotation, solve_flange
from services.sim.lab import TIMESTEP_S, Lab, SimError
from services.sim.placement import HOME_Q
from tests.sim.sim_scripted import move, on_scale, pick_tool, stand, top_approach

WATER = load_reagents().get("water").density_g_ml


@pytest.fixture(scope="module")
def lab() -> Iterator[Lab]:
    lab = Lab()
    yield lab
    lab.close()


def test_pump_doses_at_its_flow_and_the_scale_sees_it(lab: Lab) -> None:
    lab.reset(None)
    on_scale(lab, "beaker_A")
    v0, g0, b0 = lab.liquid.contents["beaker_A"].volume_ml, lab.scale_raw().mass_g, lab.liquid.balance_g
    lab.dispense_start("beaker_A", "water", 5.0, 1.0)
    lab.run_for(2.0)
    # 1 ml/s, delivered once per 10 ms device tick: 2.00 ml after 2 s (one tick either side).
    assert lab.liquid.contents["beaker_A"].volume_ml - v0 == pytest.approx(2.0, abs=0.011)
    assert lab.dispense_result() is None
    lab.run_for(3.5)
    res = lab.dispense_result()
    assert res is not None and res.completed and res.dispensed_ml == pytest.approx(5.0, abs=1e-12)
    assert res.spilled_ml == 0.0
    assert lab.liquid.contents["beaker_A"].volume_ml - v0 == pytest.approx(5.0, abs=1e-9)  # 500 float additions
    lab.run_for(1.5)
    # The dose reaches the display through the force sensor: 5 ml x 0.997 g/ml = 4.985 g.
    assert lab.scale_raw().mass_g - g0 == pytest.approx(5.0 * WATER, abs=0.05)
    assert lab.liquid.balance_g == pytest.approx(b0, abs=1e-9)
    assert lab.contents().dispensed_ml == pytest.approx(5.0, abs=1e-12)


def test_pump_stops_early_and_spills_with_no_vessel_under_it(lab: Lab) -> None:
    lab.reset(None)
    on_scale(lab, "flask_A")
    lab.dispense_start("flask_A", "ethanol", 20.0, 2.0)
    with pytest.raises(SimError, match="busy dosing flask_A"):
        lab.dispense_start("flask_A", "ethanol", 1.0, 1.0)
    lab.run_for(1.0)
    stopped = lab.dispense_stop()
    assert stopped is not None and not stopped.completed and stopped.detail == "stopped"
    assert stopped.dispensed_ml == pytest.approx(2.0, abs=0.021)
    assert lab.dispense_stop() is None  # idle now
    lab.dispense_start("flask_A", "ethanol", 1.0, 1.0)
    lab.run_for(0.2)
    stand(lab, "flask_A", -0.2, -0.35, 0.0)  # lifted off the scale mid-dose, set down behind the arm
    lab.run_for(1.0)
    res = lab.dispense_result()
    assert res is not None and res.completed
    assert res.spilled_ml == pytest.approx(0.8, abs=0.011)
    assert lab.liquid.spilled_by["pump"] == pytest.approx(res.spilled_ml, abs=1e-12)


def test_an_overdose_overflows_and_is_spilled(lab: Lab) -> None:
    lab.reset(None)
    on_scale(lab, "tube_A")  # 15 ml tube holding 7.5 ml
    b0 = lab.liquid.balance_g
    lab.dispense_start("tube_A", "water", 10.0, 5.0)
    lab.run_for(4.0)
    res = lab.dispense_result()
    assert res is not None and res.completed and res.dispensed_ml == pytest.approx(10.0)
    v = lab.liquid.contents["tube_A"].volume_ml
    assert v == pytest.approx(15.0, abs=0.05)  # back down to the rim (a hair below: the tube stands a hair off vertical)
    assert lab.liquid.spilled_by["tube_A"] == pytest.approx(17.5 - v, abs=1e-9)
    assert lab.liquid.balance_g == pytest.approx(b0, abs=1e-9)


@pytest.mark.parametrize(
    ("args", "code", "text"),
    [
        (("beaker_Z", "water", 5.0, 1.0), "unknown_object", "unknown object 'beaker_Z'"),
        (("box_A", "water", 5.0, 1.0), "invalid_request", "box_A is a box, not a vessel"),
        (("beaker_B", "water", 5.0, 1.0), "infeasible", "beaker_B is not on the scale (the scale holds beaker_A)"),
        (("beaker_A", "mercury", 5.0, 1.0), "invalid_request", "unknown reagent 'mercury'; reagents: water"),
        (("beaker_A", "water", 5.0, 9.0), "invalid_request", "flow_ml_s must be in (0, 5]"),
        (("beaker_A", "water", -1.0, 1.0), "invalid_request", "volume_ml must be > 0"),
    ],
)
def test_pump_refuses_what_it_cannot_do(lab: Lab, args: tuple[str, str, float, float], code: str, text: str) -> None:
    lab.reset(None)
    on_scale(lab, "beaker_A")
    with pytest.raises(SimError) as e:
        lab.dispense_start(*args)
    assert e.value.code == code and text in e.value.message


def test_drain_empties_and_rinses_on_the_books(lab: Lab) -> None:
    lab.reset(None)
    b0, spilled0 = lab.liquid.balance_g, dict(lab.liquid.spilled_ml)
    before = lab.manifest()
    rep = lab.drain("beaker_B", "ethanol", 12.0)
    assert rep.drained_ml == pytest.approx(100.0, abs=1e-12) and rep.drained_parts_ml == {"water": 100.0}
    assert rep.rinse_ml == 12.0
    assert lab.liquid.contents["beaker_B"].volume_ml == 0.0
    assert lab.liquid.drained_ml == {"water": 100.0, "ethanol": 12.0}
    assert lab.liquid.spilled_ml == spilled0  # drained, not spilled
    assert lab.liquid.balance_g == pytest.approx(b0, abs=1e-9)
    assert lab.m.body_mass[lab.m.body("beaker_B").id] == pytest.approx(load_labware().kinds["beaker"].mass_empty_kg)
    assert lab.manifest() == before  # declared at reset, not sensed
    with pytest.raises(SimError, match="box_B is a box, not a vessel"):
        lab.drain("box_B")
    with pytest.raises(SimError, match="rinse_ml must be in"):
        lab.drain("tube_A", "water", 50.0)


def test_manifest_is_the_inventory_declared_at_reset(lab: Lab) -> None:
    lab.reset(None)
    items = {i.id: i for i in lab.manifest().items}
    assert list(items) == list(load_labware().instances)
    assert (items["beaker_A"].kind, items["beaker_A"].volume_ml, items["beaker_A"].reagent) == ("beaker", 100.0, "water")
    assert (items["tube_B"].volume_ml, items["box_D"].kind, items["box_D"].volume_ml, items["box_D"].reagent) == (
        7.5, "box", 0.0, None)
    lab.reset(11)
    m = lab.manifest()
    assert m.seed == 11
    for it in m.items:
        c = lab.liquid.contents.get(it.id)
        if c is None:
            assert it.volume_ml == 0.0 and it.reagent is None
        else:
            assert it.volume_ml == c.volume_ml and it.reagent == next(iter(c.parts_ml))


def _trajectory(lab: Lab, q1: np.ndarray, duration_s: float, allowed: tuple[str, ...] = ()) -> JointTrajectory:
    q0 = tuple(lab.joint_states().position_rad)
    return JointTrajectory(t_s=(0.0, duration_s), q_rad=(q0, tuple(q1)), allowed_contacts=allowed)


def test_sweeping_through_a_beaker_names_the_contact(lab: Lab) -> None:
    lab.reset(None)
    c = np.array(lab.poses(("beaker_A",)).objects[0].T_base_obj.position_m)
    q_above = solve_flange(lab.m, np.array(HOME_Q), c + [0, 0, 0.2], down_rotation(0.0))
    q_in = solve_flange(lab.m, q_above, c + [0, 0, 0.01], down_rotation(0.0))  # flange inside the beaker
    lab.execute_trajectory(_trajectory(lab, q_in, 1.5))
    while lab.trajectory_result() is None:
        lab.step(5)
    res = lab.trajectory_result()
    assert res is not None and res.completed
    hits = {(k.robot_part, k.other) for k in res.contacts}
    assert ("fr5_link6", "beaker_A") in hits
    assert all(k.max_depth_m > 0 and 0 < k.first_s <= 1.5 + 0.5 for k in res.contacts)
    link6 = next(k for k in res.contacts if k.robot_part == "fr5_link6" and k.other == "beaker_A")
    # The flange ends 1 cm above the beaker's centre, 3.25 cm below its rim: the link-6 cylinder
    # (0.04 m radius, reaching 0.1 m back from the flange) then sits 0.0325 m deep in it, or more.
    assert link6.max_depth_m > 0.03
    # Back out, allowing beaker_A this time: nothing is reported.
    lab.execute_trajectory(_trajectory(lab, np.array(HOME_Q), 1.5, allowed=("beaker_A",)))
    lab.run_for(2.2)
    res2 = lab.trajectory_result()
    assert res2 is not None and res2.contacts == ()
    with pytest.raises(SimError) as e:
        lab.execute_trajectory(_trajectory(lab, np.array(HOME_Q), 1.0, allowed=("beaker_Z",)))
    assert e.value.code == "unknown_object" and e.value.object_id == "beaker_Z"


def test_a_free_path_reports_no_contact(lab: Lab) -> None:
    lab.reset(None)
    q1 = np.array(HOME_Q) + [0.4, 0.1, -0.1, 0.2, 0.3, 0.5]
    res = lab.run_trajectory(_trajectory(lab, q1, 1.0))
    assert res.completed and res.contacts == ()


def test_stop_halts_the_arm_where_it_is(lab: Lab) -> None:
    lab.reset(None)
    q0 = np.array(lab.joint_states().position_rad)
    lab.execute_trajectory(_trajectory(lab, q0 + [0.8, 0, 0, 0, 0, 0], 2.0))
    lab.run_for(0.5)
    with pytest.raises(SimError, match="trajectory is running"):
        lab.wrist_velocity(WristVelocity(velocity_rad_s=0.1))
    q_stop = np.array(lab.joint_states().position_rad)
    res = lab.stop_arm()
    assert res is not None and not res.completed and res.detail == "stopped"
    assert res.duration_s == pytest.approx(0.5, abs=2 * TIMESTEP_S)
    assert lab.stop_arm() is None  # nothing running any more
    lab.run_for(0.5)
    q_after = np.array(lab.joint_states().position_rad)
    # j1 moved at ~0.3 rad/s when stopped; the servo brakes it within a few mrad of that point.
    assert abs(q_after[0] - q_stop[0]) < 0.01 and q_stop[0] - q0[0] > 0.05
    assert float(np.max(np.abs(lab.joint_states().velocity_rad_s))) < 1e-3
    assert lab.trajectory_result() == res
    lab.wrist_velocity(WristVelocity(velocity_rad_s=0.1, duration_s=0.1))  # accepted once stopped


def test_trajectory_ends_once_settled(lab: Lab) -> None:
    lab.reset(None)
    q0 = np.array(lab.joint_states().position_rad)
    lab.execute_trajectory(_trajectory(lab, q0 + [0.2, -0.1, 0.1, 0.0, 0.2, 0.3], 1.0))
    t0 = lab.d.time
    while lab.trajectory_result() is None:
        lab.step(1)
    res = lab.trajectory_result()
    assert res is not None and res.completed and res.final_error_rad <= 1e-3
    assert 1.0 <= lab.d.time - t0 <= 1.0 + 0.5 + TIMESTEP_S
    assert math.isclose(res.duration_s, 1.0)


def test_a_mounted_tool_pressed_into_the_table_is_named(lab: Lab) -> None:
    lab.reset(None)
    pick_tool(lab, "two_finger")
    move(lab, np.array(HOME_Q), 2.0)
    q_above = top_approach(lab, np.array([0.30, -0.27, 0.03]), "two_finger")  # TCP 3 cm over G4 (empty)
    assert lab.trajectory_result() is not None and lab.trajectory_result().contacts == ()  # type: ignore[union-attr]
    tcp = lab._tcp_offset["two_finger"]
    q_in = solve_flange(lab.m, q_above, np.array([0.30, -0.27, tcp - 0.01]), down_rotation(0.0))  # TCP 1 cm into it
    res = lab.run_trajectory(_trajectory(lab, q_in, 1.0))
    parts = {(k.robot_part, k.other) for k in res.contacts}
    # The finger pads (their bodies) reach below the TCP: they go into the table top.
    assert ("two_finger_finger0", "table") in parts and ("two_finger_finger1", "table") in parts
    assert all(k.other == "table" for k in res.contacts)
