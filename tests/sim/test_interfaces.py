"""Commands and readers of the Lab: trajectory checks and tracking, wrist velocity, messages,
the calibration file, and the random scenes' tag guarantee."""

import pathlib

import msgspec
import numpy as np
import pytest

from models import HERE, load_labware, load_tools
from schemas.base import Message
from schemas.calibration import CalibrationFile
from schemas.sim import ROUTES, JointTrajectory, WristVelocity
from services.sim.cameras import detect_tags
from services.sim.lab import TIMESTEP_S, Lab, SimError


@pytest.fixture(scope="module")
def lab() -> Lab:
    return Lab()


def test_trajectory_is_checked(lab: Lab) -> None:
    q = tuple(lab.joint_states().position_rad)
    with pytest.raises(SimError, match="increase"):
        lab.execute_trajectory(JointTrajectory(t_s=(0.0, 0.0), q_rad=(q, q)))
    with pytest.raises(SimError, match="6 joints"):
        lab.execute_trajectory(JointTrajectory(t_s=(0.0, 1.0), q_rad=(q, q[:5])))
    bad = list(q)
    bad[2] = 3.0
    with pytest.raises(SimError, match="j3") as e:
        lab.execute_trajectory(JointTrajectory(t_s=(0.0, 1.0), q_rad=(q, tuple(bad))))
    assert e.value.code == "infeasible"


def test_trajectory_tracks_and_reports_error(lab: Lab) -> None:
    lab.reset(None)
    q0 = np.array(lab.joint_states().position_rad)
    q1 = q0 + [0.3, -0.2, 0.25, 0.2, -0.3, 0.5]
    res = lab.run_trajectory(JointTrajectory(t_s=(0.0, 1.0, 2.0), q_rad=(tuple(q0), tuple((q0 + q1) / 2), tuple(q1))))
    assert res.duration_s == 2.0
    assert res.final_error_rad < 1e-3
    assert 1e-4 < res.max_tracking_error_rad < 0.05  # a servo lags a moving target, but not by much
    np.testing.assert_allclose(lab.joint_states().position_rad, q1, atol=1e-3)


def test_wrist_velocity_integrates_the_target(lab: Lab) -> None:
    lab.reset(None)
    q0 = np.array(lab.joint_states().position_rad)
    lab.wrist_velocity(WristVelocity(joint="j6", velocity_rad_s=0.5, duration_s=0.4))
    lab.run_for(1.0)
    q = np.array(lab.joint_states().position_rad)
    assert q[5] - q0[5] == pytest.approx(0.5 * 0.4, abs=TIMESTEP_S * 0.5 + 1e-3)
    np.testing.assert_allclose(q[:5], q0[:5], atol=1e-3)


def test_readers_are_valid_messages(lab: Lab) -> None:
    lab.reset(None)
    lab.step(10)
    for msg in (
        lab.clock(),
        lab.joint_states(),
        lab.tool_state(),
        lab.scale_raw(),
        lab.hotplate_raw(),
        lab.contents(),
        lab.poses(),
    ):
        raw = msgspec.json.encode(msg)
        assert msgspec.json.decode(raw, type=type(msg)) == msg
        assert msg.header.stamp_ns == round(lab.d.time * 1e9)
    assert len(lab.poses().objects) == 21
    assert len(lab.contents().vessels) == 16
    assert all(issubclass(r.type, Message) for r in ROUTES)
    with pytest.raises(SimError) as e:
        lab.poses(("beaker_Z",))
    assert e.value.code == "unknown_object"


def test_committed_calibration_file_matches_the_model(lab: Lab, tmp_path: pathlib.Path) -> None:
    lab.reset(None)
    lab.write_calibration(tmp_path / "calib.json")
    fresh = msgspec.json.decode((tmp_path / "calib.json").read_bytes(), type=CalibrationFile)
    committed = msgspec.json.decode((HERE / "camera_calibration.json").read_bytes(), type=CalibrationFile)
    assert fresh == committed


@pytest.mark.parametrize("seed", [3, 17])
def test_random_scenes_show_every_tag(lab: Lab, seed: int) -> None:
    lab.reset(seed)
    seen = set().union(*(detect_tags(lab.render(c)) for c in lab.scene.cameras))
    assert seen == set(load_labware().instances.values())
    cells = [p.cell for p in lab.plan.placements if p.cell is not None]
    assert 4 <= len(cells) == len(set(cells)) <= 7


@pytest.mark.parametrize("tool", ["two_finger", "three_finger", "suction"])
def test_tools_match_tools_json(lab: Lab, tool: str) -> None:
    spec = load_tools().tools[tool]
    m = lab.m
    b = m.body(f"tool_{tool}").id
    assert m.body_subtreemass[b] == pytest.approx(spec.mass_kg, abs=1e-9)
    np.testing.assert_allclose(m.site_pos[m.site(f"{tool}_tcp").id], [0, 0, spec.flange_to_tcp_m], atol=1e-12)
    acts = lab._finger_act[tool]
    if spec.grasp == "suction":
        assert acts == []
    else:
        # Fully open, the pads' inner faces are max_grip_width_m apart.
        assert [2 * m.actuator_ctrlrange[a, 1] for a in acts] == pytest.approx([spec.max_grip_width_m] * len(acts))


def test_frame_message_carries_the_pixels(lab: Lab) -> None:
    lab.reset(None)
    header, pixels = lab.frame("cam2")
    assert (header.camera, header.width_px, header.height_px, header.encoding) == ("cam2", 1280, 960, "rgb8")
    assert pixels == lab.render("cam2").tobytes()  # renders of one state are identical
    assert len(pixels) == 1280 * 960 * 3
