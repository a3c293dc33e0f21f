"""The stepped in-process lab: sim time passes only while a skill waits, streams come through
perception's filters, trajectories end, perception grounds the scene, refusals are typed errors."""

from __future__ import annotations

import math
import pathlib
from collections.abc import Iterator

import numpy as np
import pytest

from models import load_layout
from schemas.perception import WorldStateRequest
from schemas.sim import JointTrajectory
from services.sim.placement import Placement, default_plan, plan_with
from services.skills.lab_stepped import SteppedLab
from services.skills.ports import SkillError


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SteppedLab]:
    lab = SteppedLab(calibration=tmp_path_factory.mktemp("stepped") / "calibration.json")
    yield lab
    lab.close()


def test_sim_time_passes_only_while_a_skill_waits(lab: SteppedLab) -> None:
    t0 = lab.now_s()
    assert lab.now_s() == t0  # nothing steps behind the caller's back
    lab.sleep_s(0.5)
    assert 0.5 <= lab.now_s() - t0 < 0.5 + 0.021  # whole 20 ms chunks
    t1 = lab.now_s()
    lab.sleep_s(1e-12)  # a loop's rounding error: still one chunk, or a loop on sim time would spin
    assert lab.now_s() - t1 == pytest.approx(0.02, abs=1e-9)
    r = lab.scale()
    assert abs(r.header.stamp_ns * 1e-9 - lab.now_s()) < 0.1 and r.delay_s > 0  # perception's filter
    assert lab.temperature().temp_c == pytest.approx(lab.hotplate_state().plate_temp_c, abs=1.0)


def test_a_trajectory_runs_to_its_end(lab: SteppedLab) -> None:
    q0 = lab.joints()
    q1 = (q0[0] + 0.1, *q0[1:])
    t0 = lab.now_s()
    res = lab.run(JointTrajectory(t_s=(0.0, 1.0), q_rad=(q0, q1)))
    assert res.completed and not res.contacts
    assert lab.now_s() - t0 >= 1.0
    assert max(abs(a - b) for a, b in zip(lab.joints(), q1, strict=True)) < 0.01
    assert lab.watch.max_carry_tilt_deg == 0.0  # nothing held: nothing carried


def test_perception_grounds_the_scene_it_renders(lab: SteppedLab) -> None:
    world = lab.world_state(WorldStateRequest(targets=("beaker_A",), required=("beaker_A", "flask_B")))
    assert not world.errors
    truth = {p.object_id: p.T_base_obj.position_m for p in lab.sim.poses().objects}
    seen = {o.id: o for o in world.objects}
    assert {"beaker_A", "flask_B"} <= set(seen)
    for oid in ("beaker_A", "flask_B"):
        assert math.dist(seen[oid].pose.position_m[:2], truth[oid][:2]) < 0.01, oid
    assert seen["beaker_A"].is_target and not seen["flask_B"].is_target


def test_a_refused_command_is_a_typed_skill_error(lab: SteppedLab) -> None:
    with pytest.raises(SkillError) as e:
        lab.release("suction")  # nothing is mounted
    assert e.value.error.code == "invalid_request" and "suction" in e.value.error.message
    with pytest.raises(SkillError) as e:
        lab.dispense("flask_Z", "water", 1.0)
    assert "flask_Z" in e.value.error.message


def test_a_scene_plan_is_set_out_exactly(tmp_path: pathlib.Path) -> None:
    grid = load_layout().grid
    x, y = grid.centre("G4")
    q = tuple(default_plan().arm_q_rad)
    others = tuple(Placement(o, *grid.centre(c), 0.0, c) for o, c in (("box_A", "G1"), ("flask_A", "G11")))
    plan = plan_with((Placement("bottle_A", x, y, 0.3, "G4"), *others), q, {"bottle_A": 40.0}, np.random.default_rng(1))
    lab = SteppedLab(calibration=tmp_path / "c.json", plan=plan)
    try:
        p = next(p for p in lab.sim.poses().objects if p.object_id == "bottle_A").T_base_obj.position_m
        assert math.dist(p[:2], (x, y)) < 0.003
        item = next(i for i in lab.sim.manifest().items if i.id == "bottle_A")
        assert item.volume_ml == pytest.approx(40.0) and item.reagent == "water"
        assert max(abs(a - b) for a, b in zip(lab.joints(), q, strict=True)) < 0.01
        assert lab.tool_state().mounted is None
    finally:
        lab.close()
