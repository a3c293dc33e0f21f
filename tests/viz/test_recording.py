"""A short sim run through the viz service and the recorder, read back with the ``mcap`` library alone:
the Foxglove channels carry Foxglove's schema names and schemas, and every message validates."""

from __future__ import annotations

import json
import pathlib
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from models import CELLS, load_labware
from schemas import perception, skills
from schemas.planner import PlanReply, PlanStats, Segment, TrajectoryPoint
from schemas.sim import (
    JOINTS,
    POSES,
    RESET,
    TRAJECTORY,
    TRAJECTORY_DONE,
    JointStates,
    JointTrajectory,
    PosesRequest,
    ResetRequest,
)
from services.runtime.action import ActionClient
from services.runtime.bus import Bus
from services.runtime.config import BusConfig
from services.runtime.local import Router, spawn_service, start_router, stop_process, wait_alive
from tests.viz.foxglove_schemas import published_schema, validate
from tests.viz.test_screenshot import CHROMIUM_MISSING, chromium
from tests.waits import wait_until

REPO = pathlib.Path(__file__).resolve().parents[2]
FOXGLOVE_TOPICS = {"lab/viz/state/tf": "foxglove.FrameTransforms", "lab/viz/state/scene": "foxglove.SceneUpdate",
                   "lab/viz/state/robot": "foxglove.SceneUpdate", "lab/viz/state/plan": "foxglove.SceneUpdate",
                   "lab/viz/state/cam1": "foxglove.CompressedImage", "lab/viz/state/cam2": "foxglove.CompressedImage",
                   "lab/viz/event/log": "foxglove.Log"}


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop_process(r.proc)


def world_from_truth(bus: Bus) -> perception.WorldState:
    """A World State of every object where the sim has it, as perception publishes one at a boundary."""
    truth = bus.call(POSES, PosesRequest(), timeout_s=30)
    kinds = load_labware()
    objs = []
    for o in truth.objects:
        if o.object_id not in kinds.instances:
            continue  # the stir bar is not labware perception reports
        k = kinds.kinds[kinds.kind_of(o.object_id)]
        prim = (perception.Primitive(kind="cylinder", radius_m=k.radius_m, height_m=k.height_m) if k.primitive == "cylinder"
                else perception.Primitive(kind="box", size_m=k.size_m))
        objs.append(perception.ObjectState(id=o.object_id, kind=kinds.kind_of(o.object_id), pose=o.T_base_obj,
                                           primitive=prim, inflate_m=0.0, is_target=False, cell=None, source="fused",
                                           cameras=("cam1", "cam2"), seen_ns=0))
    return perception.WorldState(objects=tuple(objs), equipment=(), mounted_tool=None, grid={c: None for c in CELLS})


@pytest.fixture(scope="module")
def recording(router: Router, tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, perception.WorldState]:
    """A short sim run recorded through the viz service: a World State, a plan, a 0.4 rad turn of j1."""
    out = tmp_path_factory.mktemp("viz") / "run.mcap"
    sim = spawn_service("services.sim", router, env={"AUTOCHEM_SIM_RTF": "1", "AUTOCHEM_SIM_CAMERA_HZ": "2",
                                                     "MUJOCO_GL": "egl", "LP_NUM_THREADS": "1"})
    vz = spawn_service("services.viz", router)
    rec = subprocess.Popen([sys.executable, "-m", "recorder", "record", "--out", str(out), "--include", "lab/viz/**",
                            "--progress", "0"], env=router.env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    procs = [rec, vz, sim]
    try:
        with Bus.open(BusConfig(service="skills", endpoint=router.endpoint)) as bus, \
                Bus.open(BusConfig(service="perception", endpoint=router.endpoint)) as seen:
            wait_alive(bus, "sim", sim, 120)
            wait_alive(bus, "viz", vz, 60)
            wait_alive(bus, "recorder", rec, 60)
            bus.call(RESET, ResetRequest(), timeout_s=120)
            heard: dict[str, int] = {}
            lock = threading.Lock()

            def count(s: object) -> None:
                with lock:
                    k = str(s.key_expr)  # type: ignore[attr-defined]
                    heard[k] = heard.get(k, 0) + 1

            sub = bus.session.declare_subscriber("lab/viz/**", count)
            joints: list[JointStates] = []
            bus.subscribe(JOINTS, joints.append)
            start = wait_until(lambda: joints and joints[-1], 30, "joint states").position_rad
            world = world_from_truth(bus)
            seen.publish(perception.WORLD_STATE_EVENT, world)
            target = tuple(float(a) for a in np.add(start, [0.4, 0.0, 0.0, 0.0, 0.0, 0.0]))
            plan = PlanReply(points=(TrajectoryPoint(t_s=0.0, q_rad=start), TrajectoryPoint(t_s=1.0, q_rad=target)),  # type: ignore[arg-type]
                             segments=(Segment(operator="MoveFree", start=0, end=1),),
                             stats=PlanStats(attempts=1, planning_time_s=0.0, particles=1, steps=1,
                                             satisfied_particles=1, max_tilt_deg=0.0))
            bus.publish(skills.EXECUTING, skills.Executing(goal_id="g1", plan=plan))
            done = ActionClient(bus, TRAJECTORY_DONE).run(TRAJECTORY, JointTrajectory(t_s=(0.0, 1.0),
                                                                                      q_rad=(start, target)),
                                                          timeout_s=60)
            assert done.completed
            bus.publish(skills.DONE, skills.SkillDone(goal_id="g1", skill="execute", ok=True))
            wait_until(lambda: all(heard.get(t) for t in FOXGLOVE_TOPICS), 60, f"every viz topic (heard {heard})")
            sub.undeclare()
        rec.send_signal(signal.SIGINT)
        assert rec.wait(30) == 0, rec.stdout.read().decode() if rec.stdout else ""
    finally:
        for p in procs:
            stop_process(p)
    return out, world


def test_a_recorded_sim_run_carries_foxglove_channels_that_validate(
        recording: tuple[pathlib.Path, perception.WorldState]) -> None:
    out, world = recording
    with out.open("rb") as f:  # the mcap library alone, no project code, reads the file
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: c for c in summary.channels.values()}
        for topic, name in FOXGLOVE_TOPICS.items():
            ch = channels[topic]
            schema = summary.schemas[ch.schema_id]
            assert (schema.name, schema.encoding, ch.message_encoding) == (name, "jsonschema", "json"), topic
            assert json.loads(schema.data) == published_schema(name), topic
        n: dict[str, int] = {}
        tf_link1_z: list[float] = []
        scene_ids: set[str] = set()
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            msg = json.loads(message.data)
            if schema.name.startswith("foxglove."):
                validate(schema.name, msg)
            n[channel.topic] = n.get(channel.topic, 0) + 1
            if channel.topic == "lab/viz/state/tf":
                tf_link1_z += [t["rotation"]["z"] for t in msg["transforms"] if t["child_frame_id"] == "fr5_link1"]
            if channel.topic == "lab/viz/state/scene":
                scene_ids |= {e["id"] for e in msg["entities"]}
    assert all(n.get(t) for t in FOXGLOVE_TOPICS), n
    assert n["lab/viz/state/tf"] >= 10
    assert max(tf_link1_z) - min(tf_link1_z) > 0.15  # j1 turned by 0.4 rad: sin(0.2) ~ 0.2 in the quaternion
    assert {f"object/{o.id}" for o in world.objects} <= scene_ids and "cell/G1" in scene_ids
    assert {"lab/viz/state/scale", "lab/viz/state/hotplate"} <= set(n)


def test_the_render_script_draws_the_recorded_scene(recording: tuple[pathlib.Path, perception.WorldState],
                                                    tmp_path: pathlib.Path) -> None:
    out, world = recording
    png = tmp_path / "view.png"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "render_view.py"), str(out), "--out", str(png)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    # every entity is placed through its frame: the arm's 7 links, the table, 12 cells, 2 pieces of
    # equipment, the World State's objects (the plan was deleted when its goal ended)
    assert f"wrote {png}: {7 + 1 + 12 + 2 + len(world.objects)} entities (0 without a frame)" in r.stderr
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] > 1000 and img.std() > 20
    empty = tmp_path / "empty.mcap"
    with empty.open("wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    bad = subprocess.run([sys.executable, str(REPO / "scripts" / "render_view.py"), str(empty), "--out", str(png)],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and "was the viz service running?" in bad.stderr


@pytest.mark.skipif(chromium() is None, reason=CHROMIUM_MISSING)
def test_headless_chromium_draws_the_recorded_scene(recording: tuple[pathlib.Path, perception.WorldState],
                                                    tmp_path: pathlib.Path) -> None:
    out, world = recording
    png = tmp_path / "browser.png"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "screenshot_view.py"), str(out), "--out", str(png)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    # the page walks the recorded transform tree itself: the same entities as the matplotlib picture,
    # each placed, and a label for each cell, piece of equipment and object it shows
    drew = f"drew {7 + 1 + 12 + 2 + len(world.objects)} entities (0 without a frame)"
    assert drew in r.stderr, r.stderr
    labels = int(r.stderr.split(" labels;")[0].rsplit(" ", 1)[1])
    assert 12 + 2 <= labels <= 12 + 2 + len(world.objects) + 1, r.stderr
    img = cv2.imread(str(png))
    assert img is not None and img.shape[:2] == (560, 1400) and img.std() > 20
