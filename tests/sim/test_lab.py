"""Lab-level physics: the scale, the hotplate, reset determinism, tool change, tags in renders."""

import cv2
import mujoco
import numpy as np
import pytest

from models import load_labware, load_layout
from schemas.sim import JointTrajectory
from services.sim.hotplate import HotplateConfig, HotplateModel
from services.sim.kinematics import down_rotation, flange_pose, solve_flange
from services.sim.lab import Lab, SimError


@pytest.fixture(scope="module")
def lab() -> Lab:
    return Lab()


def _put_on_scale(lab: Lab, obj: str) -> None:
    m, d = lab.m, lab.d
    x, y = load_layout().grid.centre(load_layout().equipment["scale"].cell)
    j = m.joint(f"{obj}_free").id
    a, v = m.jnt_qposadr[j], m.jnt_dofadr[j]
    d.qpos[a : a + 7] = (x, y, 0.035 + lab._spec[obj].full_height_m / 2 + 1e-4, 1, 0, 0, 0)
    d.qvel[v : v + 6] = 0


def test_scale_reads_mass_after_settling_and_follows_added_liquid(lab: Lab) -> None:
    lab.reset(None)
    assert abs(lab.scale_raw().mass_g) < 0.05
    _put_on_scale(lab, "beaker_A")
    lab.run_for(2.0)
    mass_g = lab.m.body_mass[lab._body["beaker_A"]] * 1000  # empty 80 g + 100 ml of water
    assert mass_g == pytest.approx(80.0 + 100.0 * 0.997)
    readings = []
    for _ in range(50):
        lab.run_for(0.02)
        readings.append(lab.scale_raw().mass_g)
    assert max(abs(r - mass_g) for r in readings) < 0.05
    assert all(abs(r * 100 - round(r * 100)) < 1e-6 for r in readings)  # 0.01 g steps
    # Liquid poured in changes the body mass, and the reading follows through the force sensor.
    lab.liquid.contents["beaker_A"].add({"water": 20.0})
    lab._update_masses()
    lab.run_for(2.0)
    assert abs(lab.scale_raw().mass_g - (mass_g + 20.0 * 0.997)) < 0.05


def test_hotplate_reaches_80_from_20_and_holds() -> None:
    hp = HotplateModel(HotplateConfig(), np.random.default_rng(0))
    hp.set_temperature(80.0)
    temp, dt, t = 20.0, 0.01, 0.0
    reached = None
    while t < 600.0:
        hp.step(dt)
        temp = hp.contents_step(temp, True, dt)
        t += dt
        if reached is None and abs(temp - 80.0) < 0.5:
            reached = t
        if reached is not None and t > reached + 120.0:
            break
        if reached is not None:
            assert abs(temp - 80.0) < 0.5
            assert abs(hp.thermocouple_c() - 80.0) < 0.5
    assert reached is not None and reached < 300.0
    # The plate ramps no faster than its element allows (2 °C/s): 60 °C take at least 30 s.
    assert reached > 30.0


def test_vessel_on_hotplate_heats_in_the_lab(lab: Lab) -> None:
    lab.reset(None)
    m, d = lab.m, lab.d
    x, y = load_layout().grid.centre(load_layout().equipment["stirrer"].cell)
    j = m.joint("flask_B_free").id
    d.qpos[m.jnt_qposadr[j] : m.jnt_qposadr[j] + 7] = (x, y, 0.06 + 0.06 + 1e-4, 1, 0, 0, 0)
    lab.set_hotplate(60.0, 300.0)
    lab.run_for(5.0)
    assert lab.vessel_on_plate() == "flask_B"
    assert lab.hotplate.rpm == pytest.approx(300.0 * (1 - np.exp(-5.0 / 1.5)), rel=0.02)
    t = lab.liquid.contents["flask_B"].temp_c
    assert 20.5 < t < 60.0
    assert not lab.stirring()  # no stir bar inside yet


def test_reset_same_seed_same_scene(lab: Lab) -> None:
    lab.reset(11)
    q1 = lab.d.qpos.copy()
    lab.step(100)
    q1b = lab.d.qpos.copy()
    c1 = lab.contents()
    lab.reset(12)
    q2 = lab.d.qpos.copy()
    lab.reset(11)
    np.testing.assert_array_equal(lab.d.qpos, q1)
    lab.step(100)
    np.testing.assert_array_equal(lab.d.qpos, q1b)
    assert lab.contents().vessels == c1.vessels
    assert np.max(np.abs(q1 - q2)) > 0.01


def _move(lab: Lab, q: np.ndarray, duration: float = 1.5) -> None:
    q0 = np.array(lab.joint_states().position_rad)
    res = lab.run_trajectory(JointTrajectory(t_s=(0.0, duration), q_rad=(tuple(q0), tuple(q))))
    assert res.final_error_rad < 2e-3


def test_tool_change_couples_and_releases(lab: Lab) -> None:
    lab.reset(None)
    slot = np.array(load_layout().rack_slot("two_finger"))
    R = down_rotation(0.0)
    # Start the solver with the shoulder turned toward the rack (from home it falls into a poor basin).
    q_above = solve_flange(lab.m, np.array([1.5, -1.2, -1.9, -1.5, 1.57, 0.0]), slot + [0, 0, 0.12], R)
    q_dock = solve_flange(lab.m, q_above, slot, R)
    with pytest.raises(SimError):
        lab.tool("couple", "two_finger")  # flange far from the tool
    _move(lab, q_above)
    _move(lab, q_dock, 1.0)
    assert lab.tool("couple", "two_finger") == "two_finger"
    _move(lab, q_above, 1.0)
    tool_body = lab._tool_body["two_finger"]
    p_f, _ = flange_pose(lab.m, lab.d)
    assert np.linalg.norm(lab.d.xpos[tool_body] - p_f) < 0.002  # it travels with the flange
    assert lab.d.xpos[tool_body][2] > slot[2] + 0.11
    tcp, R_tcp = lab.tcp_pose()
    np.testing.assert_allclose(tcp, p_f + R_tcp[:, 2] * 0.150, atol=1e-3)
    _move(lab, q_dock, 1.0)
    assert lab.tool("release", "two_finger") is None
    _move(lab, q_above, 1.0)
    assert np.linalg.norm(lab.d.xpos[tool_body] - slot) < 0.002  # it stayed in the rack
    assert lab.tool_state().mounted is None


def test_all_20_tags_detected_in_default_scene(lab: Lab) -> None:
    lab.reset(None)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
    seen = {}
    for cam in lab.scene.cameras:
        img = lab.render(cam)
        assert img.shape == (lab.intrinsics.height_px, lab.intrinsics.width_px, 3)
        _, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
        seen[cam] = set() if ids is None else {int(i) for i in ids.ravel()}
    expected = set(load_labware().instances.values())
    assert seen["cam1"] | seen["cam2"] == expected  # union over the two cameras
    # Storage tags face the camera across the table, so only grid objects can show both views.
    assert len(seen["cam1"] & seen["cam2"]) >= 4  # measured: 4 of 20 are seen by both
    assert not (seen["cam1"] | seen["cam2"]) - expected


def test_calibration_matches_model_camera(lab: Lab) -> None:
    from services.sim.cameras import project, tag_corners_world

    lab.reset(None)
    calib = {c.name: c for c in lab.calibration().cameras}
    c = calib["cam1"]
    K, T = np.array(c.K), np.array(c.T_base_cam)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
    # The projected tag corners land on the detected ones (frames and intrinsics consistent).
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(lab.render("cam1"), cv2.COLOR_RGB2GRAY))
    inv = {v: k for k, v in load_labware().instances.items()}
    k = [int(i) for i in ids.ravel()].index(0)
    uv = project(K, T, tag_corners_world(lab.m, lab.d, inv[0]))
    assert np.max(np.abs(uv - corners[k].reshape(4, 2))) < 2.0
    mujoco.mj_forward(lab.m, lab.d)
