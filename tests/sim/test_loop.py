"""The sim thread without a bus: publish rates on sim time, determinism, goals and their one done
event, capture, pacing to the real-time factor, and the service's config."""

from __future__ import annotations

import pathlib
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator

import msgspec
import numpy as np
import pytest

from schemas.base import Error, Message
from schemas.keys import Route
from schemas.sim import (
    CAM1,
    CAM2,
    DISPENSE_DONE,
    TRAJECTORY_DONE,
    DispenseRequest,
    FrameHeader,
    JointTrajectory,
)
from services.runtime import ConfigError
from services.sim.base import SimError
from services.sim.config import DEFAULT_CALIBRATION, SimConfig
from services.sim.lab import Lab
from services.sim.loop import CHUNK_STEPS, MAX_LAG_S, RTF_WINDOW_S, SimLoop, write_calibration_if_changed
from services.sim.scene import TIMESTEP_S
from tests.sim.sim_scripted import on_scale
from tests.waits import wait_until


class ListSink:
    def __init__(self) -> None:
        self.msgs: list[tuple[str, Message, str]] = []
        self.frames: list[tuple[str, FrameHeader, bytes]] = []
        self.errors: list[Error] = []
        self.lock = threading.Lock()

    def put(self, route: Route, msg: Message, request_id: str = "") -> None:
        with self.lock:
            self.msgs.append((route.name, msg, request_id))

    def put_frame(self, route: Route, header: FrameHeader, data: bytes) -> None:
        with self.lock:
            self.frames.append((route.name, header, data))

    def report(self, error: Error) -> None:
        self.errors.append(error)

    def of(self, name: str) -> list[Message]:
        with self.lock:
            return [m for n, m, _ in self.msgs if n == name]


_BUILT: list[SimLoop] = []


def make_loop(tmp_path: pathlib.Path, wall: Callable[[], float] = time.monotonic,
              **cfg: object) -> tuple[SimLoop, ListSink]:
    sink = ListSink()
    loop = SimLoop(Lab, sink, SimConfig(calibration=tmp_path / "calib.json", **cfg), wall=wall)  # type: ignore[arg-type]
    _BUILT.append(loop)
    return loop, sink


@pytest.fixture(autouse=True)
def _close_renderers() -> Iterator[None]:
    # A renderer left to the garbage collector is freed wherever it happens to run (EGL errors):
    # close every lab a test built on its own thread, now.
    yield
    while _BUILT:
        loop = _BUILT.pop()
        if loop._thread is None and hasattr(loop, "lab"):
            loop.lab.close()


def ticks_for(seconds: float) -> int:
    return round(seconds / (CHUNK_STEPS * TIMESTEP_S))


def test_streams_go_out_at_their_rates_in_sim_time(tmp_path: pathlib.Path) -> None:
    loop, sink = make_loop(tmp_path, camera_hz=5.0)
    loop.build()
    assert (tmp_path / "calib.json").read_bytes() == DEFAULT_CALIBRATION.read_bytes()
    for _ in range(ticks_for(1.0)):
        loop.tick()
    counts = Counter(n for n, _, _ in sink.msgs)
    # One second of sim time from t = 0: the 50 Hz streams at 0.02 .. 1.00 s, then 10, 2, 5 Hz.
    assert (counts["clock"], counts["joints"], counts["scale"], counts["hotplate"], counts["contents"]) == (
        50, 50, 50, 10, 2)
    assert counts["tool"] == 5  # nothing changed: the 5 Hz floor (t = 0.02, 0.22, ..., 0.82)
    stamps = [m.header.stamp_ns for m in sink.of("joints")]  # type: ignore[attr-defined]
    assert stamps == [20_000_000 * k for k in range(1, 51)]
    assert [h.header.stamp_ns for n, h, _ in sink.frames if n == "cam1"] == [200_000_000 * k for k in range(1, 6)]
    n, h, data = sink.frames[0]
    assert len(data) == h.width_px * h.height_px * 3 == 1280 * 960 * 3


def _run_scripted(tmp_path: pathlib.Path) -> list[bytes]:
    loop, sink = make_loop(tmp_path, seed=4, camera_hz=0.0)
    loop.build()
    q0 = loop.lab.joint_states().position_rad
    q1 = tuple(np.add(q0, [0.3, -0.2, 0.2, 0.1, 0.2, 0.4]))
    for k in range(ticks_for(1.5)):
        if k == 10:
            loop.do_trajectory("g1", JointTrajectory(t_s=(0.0, 1.0), q_rad=(q0, q1)))
        loop.tick()
    enc = msgspec.json.Encoder()
    return [enc.encode(m) for n, m, _ in sink.msgs if n in ("joints", "scale", "hotplate", "contents", "tool",
                                                             "trajectory_done")]


def test_same_seed_and_commands_give_the_same_messages(tmp_path: pathlib.Path) -> None:
    a, b = _run_scripted(tmp_path), _run_scripted(tmp_path)
    assert len(a) > 150 and a == b


def test_a_trajectory_goal_ends_with_exactly_one_done(tmp_path: pathlib.Path) -> None:
    loop, sink = make_loop(tmp_path, camera_hz=0.0)
    loop.build()
    q0 = loop.lab.joint_states().position_rad
    q1 = tuple(np.add(q0, [0.2, 0.0, 0.0, 0.0, 0.0, 0.3]))
    acc = loop.do_trajectory("goal-7", JointTrajectory(t_s=(0.0, 0.6), q_rad=(q0, q1)))
    assert (acc.goal_id, acc.skill) == ("goal-7", "trajectory")
    with pytest.raises(SimError, match="busy with goal goal-7"):
        loop.do_trajectory("goal-8", JointTrajectory(t_s=(0.0, 0.6), q_rad=(q0, q1)))
    for _ in range(ticks_for(2.0)):
        loop.tick()
    done = [(m, rid) for n, m, rid in sink.msgs if n == "trajectory_done"]
    assert len(done) == 1
    res, rid = done[0]
    assert rid == "goal-7" and res.goal_id == "goal-7" and res.completed  # type: ignore[attr-defined]
    assert res.max_tracking_error_rad < 0.05 and res.final_error_rad <= 1e-3  # type: ignore[attr-defined]
    # A reset cuts a running goal short: its done goes out first, completed=False.
    loop.do_trajectory("goal-9", JointTrajectory(t_s=(0.0, 5.0), q_rad=(q1, q0)))
    loop.tick()
    loop.do_reset(None)
    last = [m for n, m, _ in sink.msgs if n == "trajectory_done"][-1]
    assert (last.goal_id, last.completed, last.detail) == ("goal-9", False, "cut short: reset")  # type: ignore[attr-defined]
    assert loop.traj_goal is None


def test_a_dispense_goal_and_its_stop(tmp_path: pathlib.Path) -> None:
    loop, sink = make_loop(tmp_path, camera_hz=0.0)
    loop.build()
    on_scale(loop.lab, "beaker_B")
    acc = loop.do_dispense("d1", DispenseRequest(vessel="beaker_B", reagent="glycerol_80", volume_ml=3.0, flow_ml_s=2.0))
    assert acc.goal_id == "d1"
    for _ in range(ticks_for(2.0)):
        loop.tick()
    (res,) = sink.of(DISPENSE_DONE.name)
    assert (res.goal_id, res.completed, res.dispensed_ml) == ("d1", True, pytest.approx(3.0))  # type: ignore[attr-defined]
    loop.do_dispense("d2", DispenseRequest(vessel="beaker_B", reagent="water", volume_ml=20.0))
    for _ in range(ticks_for(0.5)):
        loop.tick()
    stopped = loop.do_dispense_stop("at mass")
    assert stopped.stopped_goal == "d2" and stopped.dispensed_ml == pytest.approx(0.5, abs=0.011)
    last = sink.of(DISPENSE_DONE.name)[-1]
    assert (last.goal_id, last.completed, last.detail) == ("d2", False, "stopped: at mass")  # type: ignore[attr-defined]
    assert loop.do_dispense_stop("").stopped_goal is None


def test_capture_publishes_both_cameras_now(tmp_path: pathlib.Path) -> None:
    loop, sink = make_loop(tmp_path, camera_hz=0.0)
    loop.build()
    loop.tick()
    rep = loop.do_capture(())
    assert [f.camera for f in rep.frames] == ["cam1", "cam2"]
    assert [(n, h) for n, h, _ in sink.frames] == [(CAM1.name, rep.frames[0]), (CAM2.name, rep.frames[1])]
    assert all(h.header.stamp_ns == rep.header.stamp_ns == 20_000_000 for h in rep.frames)
    with pytest.raises(SimError, match="unknown camera 'cam3'; cameras: cam1, cam2"):
        loop.do_capture(("cam3",))
    for _ in range(ticks_for(1.0)):
        loop.tick()
    assert len(sink.frames) == 2  # camera_hz=0: frames only on request


class FakeWall:
    """A wall clock for the sim loop that moves only when the test moves it."""

    def __init__(self) -> None:
        self.now = 0.0
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            return self.now

    def advance(self, dt_s: float) -> None:
        with self._lock:
            self.now += dt_s


def test_the_thread_paces_sim_time_to_the_real_time_factor(tmp_path: pathlib.Path) -> None:
    wall = FakeWall()
    loop, _ = make_loop(tmp_path, rtf=2.0, camera_hz=0.0, wall=wall)
    chunk_s = CHUNK_STEPS * TIMESTEP_S
    eps = 1e-9

    def sim_time() -> float:
        return loop.call(lambda lab: lab.d.time)

    def sim_time_past(t_min: float) -> float | None:
        t = sim_time()
        return t if t > t_min else None

    loop.start()
    try:
        # The wall clock stands still: the loop steps at most the one chunk that is due at once.
        seen = [sim_time() for _ in range(20)]
        assert seen == sorted(seen) and 0.0 <= seen[0] and seen[-1] <= chunk_s + eps, seen
        # Each 10 ms of wall time lets exactly 20 ms of sim time through (rtf 2), to within the chunk
        # that was due when the wall clock stopped.
        for k in range(1, 101):
            wall.advance(0.01)
            t = wait_until(lambda k=k: sim_time_past(0.02 * k - eps), timeout_s=30, what=f"sim time {0.02 * k:.2f} s")
            assert t <= 0.02 * k + chunk_s + eps, (k, t)
        t1 = sim_time()
        assert 2.0 - eps <= t1 <= 2.0 + chunk_s + eps
        # over its 1 s window, to within the two chunks at the window's ends
        assert loop.call(lambda lab: loop.real_time_factor()) == pytest.approx(2.0, abs=2 * chunk_s / RTF_WINDOW_S)
        # Further behind than MAX_LAG_S, pacing starts afresh from now instead of sprinting to catch up.
        wall.advance(10 * MAX_LAG_S)
        t2 = wait_until(lambda: sim_time_past(t1), timeout_s=30, what="the chunk after the jump")
        after = [sim_time() for _ in range(20)]
        assert max([t2, *after]) <= t1 + chunk_s + eps, (t1, t2, after)
        with pytest.raises(ZeroDivisionError):
            loop.call(lambda lab: 1 / 0)  # an error in a job reaches the caller; the loop goes on
        wall.advance(0.05)
        wait_until(lambda: sim_time_past(t2), timeout_s=30, what="sim time to go on after the error")
    finally:
        loop.join()
    with pytest.raises(SimError) as e:
        loop.call(lambda lab: lab.d.time)
    assert e.value.code == "unavailable"


@pytest.mark.timing
def test_the_thread_keeps_the_real_time_factor_on_the_wall_clock(tmp_path: pathlib.Path) -> None:
    """The pacing against the real clock: a bound that a busy machine can break (bench/sim.py
    measures it as ``paced_rtf``)."""
    loop, _ = make_loop(tmp_path, rtf=2.0, camera_hz=0.0)
    loop.start()
    try:
        t0 = loop.call(lambda lab: lab.d.time)
        w0 = time.monotonic()
        time.sleep(1.5)  # the span measured
        t1 = loop.call(lambda lab: lab.d.time)
        rate = (t1 - t0) / (time.monotonic() - w0)
        assert 1.6 < rate < 2.2, rate  # 2x, less what a busy shared machine steals
        assert loop.call(lambda lab: loop.real_time_factor()) == pytest.approx(2.0, abs=0.4)
    finally:
        loop.join()


def test_the_calibration_file_is_rewritten_only_when_it_differs(tmp_path: pathlib.Path) -> None:
    loop, _ = make_loop(tmp_path, camera_hz=0.0)
    loop.build()
    path = tmp_path / "calib.json"
    assert not write_calibration_if_changed(loop.lab, path)
    path.write_text("{}")
    assert write_calibration_if_changed(loop.lab, path)
    assert path.read_bytes() == DEFAULT_CALIBRATION.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calib.json"]  # no temporary left behind


def test_config_from_the_environment(tmp_path: pathlib.Path) -> None:
    cfg = SimConfig.from_env({})
    assert (cfg.rtf, cfg.seed, cfg.camera_hz, cfg.calibration) == (1.0, None, 5.0, DEFAULT_CALIBRATION)
    cfg = SimConfig.from_env({"AUTOCHEM_SIM_RTF": "max", "AUTOCHEM_SIM_SEED": "12", "AUTOCHEM_SIM_CAMERA_HZ": "0",
                              "AUTOCHEM_SIM_CALIBRATION": str(tmp_path / "c.json")})
    assert (cfg.rtf, cfg.seed, cfg.camera_hz, cfg.calibration) == (None, 12, 0.0, tmp_path / "c.json")
    assert SimConfig.from_env({"AUTOCHEM_SIM_RTF": "20"}).rtf == 20.0
    for env, text in [
        ({"AUTOCHEM_SIM_RTF": "fast"}, "AUTOCHEM_SIM_RTF='fast' is not a number or 'max'"),
        ({"AUTOCHEM_SIM_RTF": "0"}, "AUTOCHEM_SIM_RTF must be in (0, 1000] or 'max', got 0.0"),
        ({"AUTOCHEM_SIM_SEED": "3.5"}, "AUTOCHEM_SIM_SEED='3.5' is not an integer"),
        ({"AUTOCHEM_SIM_SEED": "-1"}, "AUTOCHEM_SIM_SEED must be an integer >= 0, got -1"),
        ({"AUTOCHEM_SIM_CAMERA_HZ": "often"}, "AUTOCHEM_SIM_CAMERA_HZ='often' is not a number"),
        ({"AUTOCHEM_SIM_CAMERA_HZ": "120"}, "AUTOCHEM_SIM_CAMERA_HZ must be in [0, 50], got 120.0"),
        ({"AUTOCHEM_SIM_CALIBRATION": "/no/such/dir/c.json"}, "AUTOCHEM_SIM_CALIBRATION='/no/such/dir/c.json'"),
    ]:
        with pytest.raises(ConfigError) as e:
            SimConfig.from_env(env)
        assert text in str(e.value)


def test_diverged_physics_is_reported_and_the_scene_restored(tmp_path: pathlib.Path) -> None:
    loop, sink = make_loop(tmp_path, seed=2, camera_hz=0.0)
    loop.build()
    cells = {p.object_id: p.cell for p in loop.lab.plan.placements}
    q0 = loop.lab.joint_states().position_rad
    loop.do_trajectory("g", JointTrajectory(t_s=(0.0, 3.0), q_rad=(q0, tuple(np.add(q0, 0.1)))))
    real_step = loop.lab.step
    calls = [0]

    def diverge_once(n: int = 1) -> None:
        calls[0] += 1
        if calls[0] == 3:
            raise SimError("internal", "physics diverged at sim step 25 (bad accelerations)")
        real_step(n)

    loop.lab.step = diverge_once  # type: ignore[method-assign]
    for _ in range(4):
        loop.tick()
    (err,) = sink.errors
    assert err.code == "internal" and "physics diverged at sim step 25" in err.message and "(seed 2)" in err.message
    (done,) = sink.of(TRAJECTORY_DONE.name)
    assert (done.goal_id, done.completed, done.detail) == ("g", False, "cut short: physics diverged")  # type: ignore[attr-defined]
    assert {p.object_id: p.cell for p in loop.lab.plan.placements} == cells and loop.lab.seed == 2
    assert loop.lab.d.time == pytest.approx(CHUNK_STEPS * TIMESTEP_S)  # reset (sim time 0), then one more chunk
