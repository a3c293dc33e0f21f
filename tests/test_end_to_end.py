"""The whole system from compose.yaml, as processes: one sentence in, a finished experiment out.

Asserts on the sim's ground truth (poses, contents, spills, the stirrer), on the carried
vessel's tilt sampled while the run goes on, and on the recording of the run.
"""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import msgspec
import pytest

from models import load_labware, load_layout, load_reagents
from schemas import executive as ex
from schemas import sim
from schemas.base import Pose
from schemas.executive import RunReport
from services.launcher import COMPOSE, Launcher
from services.runtime.bus import Bus
from tests.conftest import free_port

SENTENCE = "move bottle_A to G4, then transfer 10 mL from beaker_A to flask_B, then stir flask_B for 10 s"
# the system's default (compose.yaml). At 3 the sim, the pour controller and the other services starved
# each other on 2 cores: the sim reached 1.3x, the controller commanded the tilt a few times a second
# of sim time instead of 50, and one pour of six runs overshot to 21 g for 10 g
RTF = "1"


def tilt_deg(quat_wxyz: tuple[float, float, float, float]) -> float:
    """Angle between an object's z axis and the world's z axis."""
    return math.degrees(math.acos(max(-1.0, min(1.0, _axis(quat_wxyz)[2]))))


def _axis(quat_wxyz: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """An object's z axis in the world frame (the third column of its rotation)."""
    w, x, y, z = quat_wxyz
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def lip_m(obj: str, pose: Pose) -> tuple[float, float, float]:
    """The rim point lowest on the tilt side (where a pour leaves the vessel), world frame."""
    lw = load_labware()
    kind = lw.kinds[lw.kind_of(obj)]
    a = _axis(pose.quat_wxyz)
    top = [p + k * kind.height_m / 2 for p, k in zip(pose.position_m, a, strict=True)]
    down = [k * a[2] for k in a]
    down[2] -= 1.0
    n = math.hypot(*down)
    return tuple(t + (d / n * kind.opening_radius_m if n > 1e-9 else 0.0) for t, d in zip(top, down, strict=True))  # type: ignore[return-value]


class Watch:
    """Samples the sim's ground truth while a run goes on: the held object's tilt, the stirrer."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.max_carry_tilt_deg = 0.0
        self.stirred_s = 0.0
        self.trajectories = 0
        self.worst = ""  # where the worst carry tilt was seen: object, lip motion, the run's phase
        self.at_grasp: list[str] = []  # each grasped object's tilt at the first poll after the grasp
        self.trace: list[dict[str, object]] = []  # every poll of a held object, for a failure's dump
        self._phase = ""
        self._held: str | None = None
        self._stop = threading.Event()
        bus.subscribe(sim.TOOL, self._on_tool)
        bus.subscribe(sim.HOTPLATE_RAW, self._on_hotplate)
        bus.subscribe(sim.TRAJECTORY_DONE, lambda m: self._count())
        bus.subscribe(ex.PROGRESS, self._on_progress)
        self._t = threading.Thread(target=self._poll, daemon=True)
        self._t.start()

    def _count(self) -> None:
        self.trajectories += 1

    def _on_progress(self, m: ex.RunProgress) -> None:
        self._phase = f"step {m.step} {m.phase} {m.detail}"

    def _on_tool(self, m: sim.ToolState) -> None:
        self._held = m.held_object

    def _on_hotplate(self, m: sim.HotplateRaw) -> None:
        if m.stirring and m.vessel_on_plate == "flask_B":
            self.stirred_s += 0.1  # the hotplate stream is 10 Hz of sim time

    def _poll(self) -> None:
        last: dict[str, tuple[float, float, float]] = {}
        polled: str | None = None
        while not self._stop.wait(0.05):
            held = self._held
            if held is None or held == "stir_bar":
                polled = held
                continue
            poses = self.bus.call(sim.POSES, sim.PosesRequest(objects=(held,)), timeout_s=5)
            for o in poses.objects:
                p = lip_m(held, o.T_base_obj)
                prev = last.get(held)
                last[held] = p
                tilt = tilt_deg(o.T_base_obj.quat_wxyz)
                if held != polled:
                    self.at_grasp.append(f"{held} {tilt:.2f} deg")
                    polled = held
                self.trace.append({"t": time.monotonic(), "held": held, "tilt_deg": round(tilt, 3),
                                   "lip_m": [round(x, 4) for x in p], "phase": self._phase,
                                   "trajectories": self.trajectories})
                # a carry moves the vessel, lip and all; a pour turns it about its lip (which stays)
                if prev is not None and math.dist(p, prev) > 0.005 and self._held == held:
                    if tilt > self.max_carry_tilt_deg:
                        self.max_carry_tilt_deg = tilt
                        self.worst = (f"{held} tilted {tilt:.2f} deg while its lip moved {math.dist(p, prev) * 1000:.0f} mm "
                                      f"between two polls, during {self._phase!r} after {self.trajectories} trajectories")

    def stop(self) -> None:
        self._stop.set()


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Bus, pathlib.Path]]:
    data = tmp_path_factory.mktemp("e2e")
    port = free_port()
    env = {"AUTOCHEM_SIM_RTF": RTF, "AUTOCHEM_LOG_LEVEL": "WARNING"}
    with Launcher(COMPOSE, port=port, echo=False, data_dir=data, env=env, health_timeout_s=180) as up:
        up.wait_all_healthy()
        with Bus.open(up.bus_config("executive")) as bus:
            yield bus, data / "recordings"


def run(bus: Bus, text: str, timeout_s: float = 900.0) -> RunReport:
    done = threading.Event()
    box: list[RunReport] = []
    acc = bus.call(ex.RUN, ex.RunRequest(text=text), timeout_s=10)

    def on_final(r: RunReport) -> None:
        if r.run_id == acc.run_id:
            box.append(r)
            done.set()

    bus.subscribe(ex.FINAL, on_final)
    deadline = time.monotonic() + timeout_s
    while not done.wait(1.0):
        rep = bus.call(ex.REPORT, ex.RunRef(run_id=acc.run_id), timeout_s=10)
        if rep.status != "running":
            return rep
        assert time.monotonic() < deadline, f"run {acc.run_id} did not finish in {timeout_s} s"
    return box[0]


@pytest.mark.slow
@pytest.mark.timeout(1500)  # start-up (health within 180 s) + the run (900 s) + teardown; not the suite's 300 s
def test_one_sentence_runs_to_the_end(system: tuple[Bus, pathlib.Path]) -> None:
    bus, recordings = system
    bus.call(sim.RESET, sim.ResetRequest(seed=None), timeout_s=30)
    before = bus.call(sim.POSES, sim.PosesRequest(), timeout_s=10)
    assert before.objects
    watch = Watch(bus)
    report = run(bus, SENTENCE)
    watch.stop()
    assert report.status == "succeeded", json.dumps(json.loads(msgspec.json.encode(report)), indent=1)
    grid = load_layout().grid
    poses = {o.object_id: o.T_base_obj for o in bus.call(sim.POSES, sim.PosesRequest(), timeout_s=10).objects}
    x, y, _ = poses["bottle_A"].position_m
    assert grid.cell_at(x, y) == "G4"
    contents = {v.object_id: v for v in _latest_contents(bus).vessels}
    water = load_reagents().get("water").density_g_ml
    assert abs(contents["flask_B"].mass_g - 10.0 * water) <= 0.2, contents["flask_B"]
    assert _latest_contents(bus).spilled_ml == 0.0
    if watch.max_carry_tilt_deg > 5.0 + 1e-6:
        (recordings.parent / "tilt_trace.json").write_text(json.dumps(watch.trace))
    assert watch.max_carry_tilt_deg <= 5.0 + 1e-6, (f"{watch.worst}; tilt at each grasp: {watch.at_grasp}; "
                                                    f"trace in {recordings.parent / 'tilt_trace.json'}")
    assert watch.stirred_s >= 10.0 - 0.5
    pour = report.steps[1].pour
    assert pour is not None and abs(pour.error_g) <= 0.2
    # the recording holds every step of the run
    files = sorted(recordings.glob("*.mcap"))
    assert files
    out = subprocess.run([sys.executable, "-m", "recorder", "cat", str(files[-1]), "--include",
                          "lab/executive/event/**"], capture_output=True, text=True, timeout=120)
    events = [json.loads(ln) for ln in out.stdout.splitlines() if ln.strip()]
    steps = {e["value"]["step"] for e in events if e["key"].endswith("/progress") and
             e["value"]["run_id"] == report.run_id}
    assert {1, 2, 3} <= steps
    assert any(e["key"].endswith("/report") and e["value"]["run_id"] == report.run_id for e in events)


@pytest.mark.timeout(600)  # the first one starts the whole system (healthy within 180 s), then a run of 120 s
@pytest.mark.parametrize(("text", "step", "obj"), [
    ("stir the empty beaker_C for 20 s", 1, "beaker_C"),
    ("transfer 5 mL from tube_Z to flask_B", 1, "tube_Z"),
])
def test_a_bad_instruction_stops_before_any_motion(system: tuple[Bus, pathlib.Path], text: str, step: int,
                                                   obj: str) -> None:
    bus, _ = system
    watch = Watch(bus)
    report = run(bus, text, timeout_s=120)
    watch.stop()
    assert report.status == "failed" and not report.moved and watch.trajectories == 0
    assert report.error is not None and obj in report.error.message
    if report.failed_step is not None:
        assert report.failed_step == step


def _latest_contents(bus: Bus) -> sim.VesselContents:
    got: list[sim.VesselContents] = []
    ev = threading.Event()

    def on_contents(m: sim.VesselContents) -> None:
        got.append(m)
        ev.set()

    bus.subscribe(sim.CONTENTS, on_contents)
    assert ev.wait(10), "no ground-truth contents from the sim"
    return got[-1]
