"""The sim service in its own process over a real loopback router (``python -m services.sim``):
reset determinism, the trajectory action and stop, camera frames, typed errors that leave it
serving, the manifest, telemetry rates in sim time, bad config, and a clean exit on SIGTERM."""

from __future__ import annotations

import json
import subprocess
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from schemas.base import Ping
from schemas.keys import ping_route
from schemas.sim import (
    CAM1,
    CAM2,
    CAPTURE,
    CLOCK,
    DISPENSE,
    GRIPPER,
    JOINTS,
    MANIFEST,
    POSES,
    RESET,
    STOP,
    TRAJECTORY,
    TRAJECTORY_DONE,
    CaptureRequest,
    DispenseRequest,
    GripperCommand,
    JointStates,
    JointTrajectory,
    ManifestRequest,
    PosesRequest,
    ResetRequest,
    StopArm,
    TrajectoryResult,
)
from services.runtime import local
from services.runtime.action import ActionClient
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig
from services.runtime.local import start_router
from tests.conftest import Router, spawn, stop
from tests.conftest import raw_get as query_raw
from tests.waits import wait_heard, wait_until


def wait_alive(bus: Bus, svc: subprocess.Popen[bytes], name: str = "sim", timeout_s: float = 60) -> None:
    local.wait_alive(bus, name, svc, timeout_s)


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop(r.proc)


@pytest.fixture(scope="module")
def client(router: Router) -> Iterator[Bus]:
    # The README's command (AUTOCHEM_SIM_RTF=max AUTOCHEM_SIM_SEED=3), cameras on request only.
    svc = spawn("services.sim", router, AUTOCHEM_SIM_RTF="max", AUTOCHEM_SIM_SEED="3", AUTOCHEM_SIM_CAMERA_HZ="0")
    try:
        with Bus.open(BusConfig(service="skills", endpoint=router.endpoint)) as bus:
            wait_alive(bus, svc)
            yield bus
    finally:
        assert stop(svc) == 0, "sim did not exit cleanly on SIGTERM"


class Collect:
    """Messages of one route, from a subscription, safe to read from the test thread."""

    def __init__(self, bus: Bus, route: Any) -> None:
        self.items: list[Any] = []
        self._lock = threading.Lock()
        bus.subscribe(route, self._add)

    def _add(self, m: Any) -> None:
        with self._lock:
            self.items.append(m)

    def snapshot(self) -> list[Any]:
        with self._lock:
            return list(self.items)

    def wait(self, pred: Any, timeout_s: float = 20.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.snapshot():
                if pred(m):
                    return m
            time.sleep(0.02)
        raise AssertionError("no matching message arrived")


def test_it_starts_in_the_configured_scene(client: Bus) -> None:
    man = client.call(MANIFEST, ManifestRequest())
    assert man.seed == 3 and len(man.items) == 20
    assert {i.reagent for i in man.items if i.volume_ml > 0} <= {"water", "ethanol", "glycerol_50", "glycerol_80"}


def test_reset_with_a_seed_twice_gives_the_same_cells_and_joints(client: Bus) -> None:
    joints = Collect(client, JOINTS)
    joints.wait(lambda m: True)  # the sim's joint states reach this subscription
    firsts = []
    replies = []
    for _ in range(2):
        with joints._lock:
            joints.items.clear()
        replies.append(client.call(RESET, ResetRequest(seed=7), timeout_s=60))
        # The first joint state after the reset (t = 20 ms of sim time) depends on nothing but the seed.
        firsts.append(joints.wait(lambda m: m.header.stamp_ns == 20_000_000))
    assert replies[0].cells == replies[1].cells and len(replies[0].cells) >= 4
    assert replies[0].arm_q_rad == replies[1].arm_q_rad
    assert isinstance(firsts[0], JointStates) and firsts[0] == firsts[1]
    np.testing.assert_allclose(firsts[0].position_rad, replies[0].arm_q_rad, atol=5e-3)
    other = client.call(RESET, ResetRequest(seed=8), timeout_s=60)
    assert other.cells != replies[0].cells


def test_trajectory_round_trip(client: Bus) -> None:
    client.call(RESET, ResetRequest(), timeout_s=60)
    q0 = client.call(POSES, PosesRequest(objects=("beaker_A",)))  # any reply: the service is there
    assert q0.objects[0].object_id == "beaker_A"
    joints = Collect(client, JOINTS)
    start = joints.wait(lambda m: True).position_rad
    target = tuple(float(a) for a in np.add(start, [0.3, -0.2, 0.2, 0.1, 0.2, 0.4]))
    mid = tuple(float(a) for a in np.add(start, target) / 2)
    actions = ActionClient(client, TRAJECTORY_DONE)
    done = actions.run(TRAJECTORY, JointTrajectory(t_s=(0.0, 0.8, 1.6), q_rad=(tuple(start), mid, target)),
                       timeout_s=60)
    assert isinstance(done, TrajectoryResult) and done.completed and done.detail == ""
    assert done.duration_s == 1.6 and 1e-4 < done.max_tracking_error_rad < 0.05 and done.final_error_rad <= 1e-3
    assert done.contacts == ()
    now = joints.wait(lambda m: m.header.stamp_ns > done.header.stamp_ns).position_rad
    np.testing.assert_allclose(now, target, atol=2e-3)


def test_stop_ends_a_running_trajectory(client: Bus) -> None:
    client.call(RESET, ResetRequest(), timeout_s=60)
    dones = Collect(client, TRAJECTORY_DONE)
    joints = Collect(client, JOINTS)
    wait_heard(client, JOINTS)  # the sim knows both subscriptions
    q0 = client.call(STOP, StopArm()).position_rad  # nothing runs: stops nothing, says where the arm is
    far = (q0[0] + 1.0, *q0[1:])
    acc = client.call(TRAJECTORY, JointTrajectory(t_s=(0.0, 30.0), q_rad=(tuple(q0), far)), request_id="goal-stop")
    assert acc.goal_id == "goal-stop"
    with pytest.raises(RpcError) as busy:
        client.call(TRAJECTORY, JointTrajectory(t_s=(0.0, 1.0), q_rad=(tuple(q0), far)))
    assert busy.value.error.code == "invalid_request" and "busy with goal goal-stop" in busy.value.error.message
    with joints._lock:
        joints.items.clear()
    joints.wait(lambda m: m.position_rad[0] - q0[0] > 1e-3)  # the arm is on its way
    rep = client.call(STOP, StopArm(reason="test"))
    assert rep.stopped_goal == "goal-stop"
    done = dones.wait(lambda m: m.goal_id == "goal-stop")
    assert not done.completed and done.detail == "stopped: test" and 0 < done.duration_s < 30.0
    np.testing.assert_allclose(rep.position_rad[1:], q0[1:], atol=2e-3)
    assert 0 < rep.position_rad[0] - q0[0] < 1.0


def test_the_arm_stops_when_the_skills_service_goes_away(router: Router, client: Bus) -> None:
    client.call(RESET, ResetRequest(), timeout_s=60)
    dones = Collect(client, TRAJECTORY_DONE)
    wait_heard(client, JOINTS)
    q0 = client.call(STOP, StopArm()).position_rad
    far = (q0[0] + 1.0, *q0[1:])
    with Bus.open(BusConfig(service="skills", endpoint=router.endpoint)) as commander:
        commander.declare_alive()
        commander.call(TRAJECTORY, JointTrajectory(t_s=(0.0, 30.0), q_rad=(tuple(q0), far)), request_id="orphan")
    # the commander's session is closed: its token is gone, and with it whoever was moving the arm
    done = dones.wait(lambda m: m.goal_id == "orphan")
    assert not done.completed and done.detail == "stopped: the skills service went away"
    assert done.duration_s < 30.0


def test_capture_sends_frames_with_header_and_pixels(client: Bus) -> None:
    frames = {1: Collect(client, CAM1), 2: Collect(client, CAM2)}
    wait_heard(client, JOINTS)  # the sim knows both subscriptions (cameras off: frames only on request)
    rep = client.call(CAPTURE, CaptureRequest(), timeout_s=20)
    assert [f.camera for f in rep.frames] == ["cam1", "cam2"]
    for k, h in zip((1, 2), rep.frames, strict=True):
        header, data = frames[k].wait(lambda item, h=h: item[0] == h)
        assert (header.width_px, header.height_px, header.encoding) == (1280, 960, "rgb8")
        assert isinstance(data, bytes) and len(data) == header.width_px * header.height_px * 3
        img = np.frombuffer(data, np.uint8).reshape(header.height_px, header.width_px, 3)
        assert 30 < img.mean() < 230 and img.std() > 10  # a lit scene, not a blank buffer


def raw_get(bus: Bus, key: str, payload: bytes) -> tuple[str, dict[str, Any]]:
    return query_raw(bus, key, payload, timeout_s=20)


def test_bad_requests_get_typed_errors_and_it_keeps_serving(client: Bus) -> None:
    kind, err = raw_get(client, "lab/sim/rpc/reset", b"{not json")
    assert kind == "err" and err["code"] == "decode" and err["service"] == "sim"
    kind, err = raw_get(client, "lab/sim/rpc/trajectory", b'{"t_s": [0, 1]}')
    assert kind == "err" and err["code"] == "validation" and err["field"] == "q_rad"
    with pytest.raises(RpcError) as unknown:
        client.call(POSES, PosesRequest(objects=("beaker_Z",)))
    assert unknown.value.error.code == "unknown_object" and unknown.value.error.object_id == "beaker_Z"
    with pytest.raises(RpcError) as refused:
        client.call(GRIPPER, GripperCommand(action="close"))
    assert refused.value.error.code == "invalid_request"
    assert "mounted tool is None, not a finger gripper" in refused.value.error.message
    with pytest.raises(RpcError) as off_scale:
        client.call(DISPENSE, DispenseRequest(vessel="beaker_A", reagent="water", volume_ml=5.0))
    assert off_scale.value.error.code == "infeasible" and off_scale.value.error.object_id == "beaker_A"
    assert "beaker_A is not on the scale (nothing stands on the scale)" in off_scale.value.error.message
    # numpy's generator takes no negative seed: refused as such (the route fuzz found an internal error)
    with pytest.raises(RpcError) as negative:
        client.call(RESET, ResetRequest(seed=-1583), timeout_s=60)
    assert negative.value.error.code == "invalid_request" and "seed -1583 is negative" in negative.value.error.message
    # A command typed into zenoh-cli (no encoding) works as well as a typed one.
    kind, rep = raw_get(client, "lab/sim/rpc/poses", b'{"objects": ["flask_B"]}')
    assert kind == "ok" and rep["objects"][0]["object_id"] == "flask_B"
    assert client.call(ping_route("sim"), Ping(payload="still here")).payload == "still here"


def test_manifest_is_the_declared_inventory(client: Bus) -> None:
    client.call(RESET, ResetRequest(), timeout_s=60)
    man = client.call(MANIFEST, ManifestRequest())
    items = {i.id: i for i in man.items}
    assert len(items) == 20 and man.seed is None
    assert (items["beaker_A"].kind, items["beaker_A"].volume_ml, items["beaker_A"].reagent) == ("beaker", 100.0, "water")
    assert (items["flask_C"].kind, items["flask_C"].volume_ml, items["flask_C"].reagent) == ("flask", 0.0, None)
    assert (items["box_A"].volume_ml, items["box_A"].reagent) == (0.0, None)


def test_clock_runs_on_sim_time_and_reports_its_rate(client: Bus) -> None:
    clocks = Collect(client, CLOCK)
    wait_until(lambda: len(clocks.snapshot()) > 30, timeout_s=60, what="31 clock messages")
    got = clocks.snapshot()
    steps = np.diff([c.sim_time_ns for c in got[-20:]])
    assert set(steps.tolist()) == {20_000_000}  # 50 Hz of sim time, none lost on the way
    # the rate it reports: sim seconds per wall second, positive from the second chunk after a reset on
    assert all(c.real_time_factor > 0.0 for c in got[1:]), [c.real_time_factor for c in got]


@pytest.mark.timing
def test_clock_reports_faster_than_real_time_at_max(client: Bus) -> None:
    """"max" outruns the wall clock: a bound that a busy machine can break (bench/sim.py measures
    the figure as ``service_rtf_cameras_off``)."""
    clocks = Collect(client, CLOCK)
    wait_until(lambda: len(clocks.snapshot()) > 30, timeout_s=60, what="31 clock messages")
    time.sleep(1.0)  # a full RTF window of running
    assert clocks.snapshot()[-1].real_time_factor > 1.5


def test_bad_config_exits_2_naming_the_variable(router: Router) -> None:
    p = spawn("services.sim", router, AUTOCHEM_SIM_RTF="fast")
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 2 and b"AUTOCHEM_SIM_RTF='fast' is not a number or 'max'" in out


def test_cameras_on_a_rate_and_sigterm(router: Router, tmp_path: Any) -> None:
    calib = tmp_path / "calib.json"
    svc = spawn("services.sim", router, AUTOCHEM_SIM_RTF="1", AUTOCHEM_SIM_CAMERA_HZ="5",
                AUTOCHEM_SIM_CALIBRATION=str(calib), AUTOCHEM_BUS_ROOT="lab2")
    try:
        with Bus.open(BusConfig(service="perception", endpoint=router.endpoint, root="lab2")) as bus:
            frames = Collect(bus, CAM1)
            wait_alive(bus, svc)
            frames.wait(lambda item: len(frames.snapshot()) >= 3, timeout_s=30)
            stamps = [h.header.stamp_ns for h, _ in frames.snapshot()]
            assert all(s % 200_000_000 == 0 for s in stamps) and len(set(np.diff(stamps).tolist())) == 1
            assert json.loads(calib.read_text())["cameras"][0]["name"] == "cam1"
    finally:
        assert stop(svc) == 0, "sim did not exit cleanly on SIGTERM"
