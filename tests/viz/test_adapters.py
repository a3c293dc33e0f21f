"""The pure adapters: project messages -> Foxglove messages, checked on values and against Foxglove's schemas."""

from __future__ import annotations

import base64
import json
import math

import cv2
import jsonschema
import msgspec
import numpy as np
import pytest

from models import CELLS, load_layout, load_tools
from schemas.base import Error, Header, Pose
from schemas.executive import RunProgress
from schemas.perception import ObjectState, Primitive, WorldState
from schemas.planner import PlanReply, PlanStats, Segment, TrajectoryPoint
from schemas.sim import FrameHeader, HotplateRaw, ScaleRaw, ToolState
from schemas.skills import SkillDone
from schemas.viz import SceneUpdate
from services.viz import adapters
from services.viz.frames import LabFrames, compose, inverse
from services.viz.robot import arm_model
from tests.viz.foxglove_schemas import validate

NOW = 1_700_000_000_123_456_789
ARM = arm_model()


def as_json(msg: msgspec.Struct) -> dict:  # type: ignore[type-arg]
    return json.loads(msgspec.json.encode(msg))


def tool_state(x: float = 0.3, y: float = 0.0, z: float = 0.3, held: str | None = None) -> ToolState:
    return ToolState(header=Header(), mounted="two_finger", opening_m=0.05, closed=held is not None, suction_on=False,
                     held_object=held, T_base_tcp=Pose(position_m=(x, y, z)))


def vessel(oid: str = "beaker_A", radius: float = 0.035, height: float = 0.1, target: bool = False) -> ObjectState:
    return ObjectState(id=oid, kind=oid.rsplit("_", 1)[0], pose=Pose(position_m=(0.45, 0.09, height / 2)),
                       primitive=Primitive(kind="cylinder", radius_m=radius, height_m=height), inflate_m=0.01,
                       is_target=target, cell="G6", source="fused", cameras=("cam1", "cam2"), seen_ns=5)


def test_stamp_splits_unix_nanoseconds_and_refuses_negative_ones() -> None:
    t = adapters.stamp(NOW)
    assert (t.sec, t.nsec) == (1_700_000_000, 123_456_789)
    with pytest.raises(ValueError, match=">= 0 ns"):
        adapters.stamp(-1)


def test_a_pose_becomes_position_and_an_xyzw_orientation() -> None:
    p = adapters.fpose(Pose(position_m=(0.1, -0.2, 0.3), quat_wxyz=(0.5, 0.1, 0.2, 0.3)))
    assert (p.position.x, p.position.y, p.position.z) == (0.1, -0.2, 0.3)
    assert (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w) == (0.1, 0.2, 0.3, 0.5)


def test_arm_links_at_zero_joints_sit_where_the_mjcf_chain_puts_them() -> None:
    # fr5.xml: j2 at z 0.152 (rotated +90 deg about x), j3 at x -0.425, j4 at x -0.39501, j5 at
    # z 0.1021 of link4 (-> -y in base), j6 at z 0.102 of link5 (rotated 180 deg about x: -> -z)
    poses = {lp.name: lp.pos_m for lp in ARM.link_poses((0.0,) * 6)}
    expected = {"fr5_link1": (0, 0, 0), "fr5_link2": (0, 0, 0.152), "fr5_link3": (-0.425, 0, 0.152),
                "fr5_link4": (-0.82001, 0, 0.152), "fr5_link5": (-0.82001, -0.1021, 0.152),
                "fr5_link6": (-0.82001, -0.1021, 0.05)}
    for name, pos in expected.items():
        assert np.allclose(poses[name], pos, atol=1e-9), name
    with pytest.raises(ValueError, match="6 finite"):
        ARM.link_poses((0.0,) * 5)


def test_frame_transforms_carry_links_flange_tcp_and_objects() -> None:
    q = (0.3, -1.0, 1.2, 0.0, 0.5, 0.0)
    beaker = Pose(position_m=(0.45, 0.09, 0.05), quat_wxyz=(0.0, 0.0, 0.0, 1.0))
    msg = adapters.frame_transforms(ARM, q, tool_state(0.3, 0.1, 0.25), {"beaker_A": ("base", beaker)}, NOW)
    by_child = {t.child_frame_id: t for t in msg.transforms}
    assert set(by_child) == {"fr5_base", *(f"fr5_link{i}" for i in range(1, 7)), "flange", "tcp", "beaker_A"}
    assert by_child["flange"].parent_frame_id == "fr5_link6" and by_child["flange"].translation.z == pytest.approx(0.1)
    tcp = by_child["tcp"]
    assert (tcp.parent_frame_id, tcp.translation.x, tcp.translation.y, tcp.translation.z) == ("base", 0.3, 0.1, 0.25)
    b = by_child["beaker_A"]
    assert (b.rotation.x, b.rotation.w) == (0.0, 0.0) and b.rotation.z == 1.0
    link1 = by_child["fr5_link1"].rotation  # j1 turns link1 about z by q1
    assert link1.w == pytest.approx(math.cos(0.15)) and link1.z == pytest.approx(math.sin(0.15))
    assert by_child["fr5_link3"].timestamp.sec == NOW // 10**9
    validate("foxglove.FrameTransforms", as_json(msg))


def test_a_vessel_becomes_a_cylinder_of_its_diameter_and_height_labelled_with_its_id() -> None:
    e = adapters.object_entity(vessel(radius=0.035, height=0.1), NOW)
    assert e.frame_id == "beaker_A" and e.id == "object/beaker_A" and e.frame_locked
    (c,) = e.cylinders
    assert (c.size.x, c.size.y, c.size.z) == (0.07, 0.07, 0.1)
    assert (c.pose.position.x, c.pose.position.y, c.pose.position.z) == (0.0, 0.0, 0.0)
    (label,) = e.texts
    assert label.text == "beaker_A" and label.pose.position.z == pytest.approx(0.05 + adapters.LABEL_LIFT_M)
    assert c.color == adapters.LABWARE_COLOR
    assert adapters.object_entity(vessel(target=True), NOW).cylinders[0].color == adapters.TARGET_COLOR
    box = ObjectState(id="box_A", kind="box", pose=Pose(position_m=(0.3, 0.27, 0.03)),
                      primitive=Primitive(kind="box", size_m=(0.06, 0.08, 0.06)), inflate_m=0.0, is_target=False,
                      cell="G1", source="single", cameras=("cam1",), seen_ns=1)
    (cube,) = adapters.object_entity(box, NOW).cubes
    assert (cube.size.x, cube.size.y, cube.size.z) == (0.06, 0.08, 0.06)


def test_the_scene_holds_the_table_the_twelve_cells_the_equipment_and_every_object() -> None:
    layout = load_layout()
    world = WorldState(objects=(vessel(),), equipment=(), mounted_tool=None, grid={c: None for c in CELLS})
    msg = adapters.world_scene(world, layout, NOW)
    assert [d.type for d in msg.deletions] == [1]  # ALL: a grounded scene replaces the last one
    ids = {e.id: e for e in msg.entities}
    assert {f"cell/{c}" for c in CELLS} <= set(ids) and {"table", "equipment/stirrer", "equipment/scale",
                                                          "object/beaker_A"} <= set(ids)
    g8 = ids["cell/G8"]
    assert (g8.cubes[0].pose.position.x, g8.cubes[0].pose.position.y) == layout.grid.centre("G8")
    assert g8.texts[0].text == "G8"
    stirrer = ids["equipment/stirrer"].cubes[0]
    assert (stirrer.pose.position.x, stirrer.pose.position.y) == layout.grid.centre("G8")
    assert (stirrer.size.x, stirrer.size.z) == (0.14, 0.06) and stirrer.pose.position.z == pytest.approx(0.03)
    assert len(adapters.world_scene(None, layout, NOW).entities) == len(msg.entities) - 1
    validate("foxglove.SceneUpdate", as_json(msg))


def test_the_robot_scene_attaches_one_entity_per_link_and_the_tool_to_the_flange() -> None:
    msg = adapters.robot_scene(ARM, tool_state(), load_tools(), NOW)
    by_id = {e.id: e for e in msg.entities}
    assert all(by_id[f"fr5_link{i}"].frame_id == f"fr5_link{i}" for i in range(1, 7))
    link2 = by_id["fr5_link2"]  # two capsules: a cylinder each, and two end spheres each
    assert len(link2.cylinders) == 2 and len(link2.spheres) == 4
    upper = max(link2.cylinders, key=lambda c: c.size.z)
    assert (upper.size.x, upper.size.z) == pytest.approx((2 * 0.058, 0.385))  # fromto -0.02 .. -0.405
    tool = by_id["tool"]
    assert tool.frame_id == "flange" and tool.cylinders[0].size.z == pytest.approx(0.15)  # two_finger flange_to_tcp_m
    bare = adapters.robot_scene(ARM, None, load_tools(), NOW)
    assert "tool" not in {e.id for e in bare.entities} and bare.deletions[0].id == "tool"
    validate("foxglove.SceneUpdate", as_json(msg))
    validate("foxglove.SceneUpdate", as_json(bare))


def test_a_held_object_rides_on_the_tcp_and_stays_where_it_is_released() -> None:
    frames = LabFrames()
    frames.on_tool(tool_state(0.45, 0.09, 0.2))
    frames.on_world(WorldState(objects=(vessel(),), equipment=(), mounted_tool="two_finger", grid={}))
    assert frames.objects()["beaker_A"][0] == "base"
    frames.on_tool(tool_state(0.45, 0.09, 0.2, held="beaker_A"))
    parent, t_tcp_obj = frames.objects()["beaker_A"]
    assert parent == "tcp" and np.allclose(t_tcp_obj.position_m, (0.0, 0.0, 0.05 - 0.2))
    frames.on_tool(tool_state(0.6, -0.27, 0.3, held="beaker_A"))
    frames.on_tool(tool_state(0.6, -0.27, 0.3, held=None))
    parent, put_down = frames.objects()["beaker_A"]
    assert parent == "base" and np.allclose(put_down.position_m, (0.6, -0.27, 0.15))


def test_pose_compose_and_inverse_are_consistent() -> None:
    a = Pose(position_m=(0.1, 0.2, 0.3), quat_wxyz=(math.cos(0.4), 0.0, math.sin(0.4), 0.0))
    ident = compose(a, inverse(a))
    assert np.allclose(ident.position_m, 0.0, atol=1e-12) and np.allclose(np.abs(ident.quat_wxyz), (1, 0, 0, 0))


def test_a_camera_frame_becomes_a_jpeg_or_an_exact_png() -> None:
    rng = np.random.default_rng(0)
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :32] = (200, 30, 10)  # red on the left, in rgb
    img[:, 32:] = rng.integers(0, 255, (48, 32, 3), np.uint8)
    header = FrameHeader(header=Header(stamp_ns=7), camera="cam2", width_px=64, height_px=48)
    jpg = adapters.compressed_image(header, img.tobytes(), NOW)
    assert jpg.format == "jpeg" and jpg.frame_id == "cam2" and jpg.data[:2] == b"\xff\xd8"
    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(jpg.data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.abs(back[8:40, 4:28].astype(int) - (200, 30, 10)).max() < 12
    png = adapters.compressed_image(header, img.tobytes(), NOW, fmt="png")
    exact = cv2.cvtColor(cv2.imdecode(np.frombuffer(png.data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(exact, img)
    wire = as_json(png)
    assert base64.b64decode(wire["data"]) == png.data
    validate("foxglove.CompressedImage", wire)
    with pytest.raises(ValueError, match="expected 9216"):
        adapters.compressed_image(header, img.tobytes()[:-1], NOW)
    with pytest.raises(ValueError, match="jpeg or png"):
        adapters.compressed_image(header, img.tobytes(), NOW, fmt="gif")


def _plan(*qs: tuple[float, ...]) -> PlanReply:
    return PlanReply(points=tuple(TrajectoryPoint(t_s=0.5 * i, q_rad=q) for i, q in enumerate(qs)),  # type: ignore[arg-type]
                     segments=(Segment(operator="MoveFree", start=0, end=len(qs) - 1),),
                     stats=PlanStats(attempts=1, planning_time_s=0.1, particles=8, steps=10, satisfied_particles=8,
                                     max_tilt_deg=0.0))


def test_the_plan_scene_draws_the_flange_path_and_the_swept_spheres() -> None:
    qs = [(0.1 * i, -1.0, 1.2, 0.0, 0.5, 0.0) for i in range(20)]
    msg = adapters.plan_scene(ARM, _plan(*qs), "g1", NOW, swept_poses=4)
    (e,) = msg.entities
    (line,) = e.lines
    assert len(line.points) == 20
    for q, p in zip(qs, line.points, strict=True):  # the path is the flange: link6's origin + 0.1 m along its z
        link6 = ARM.link_poses(q)[-1]
        flange = compose(Pose(position_m=link6.pos_m, quat_wxyz=link6.quat_wxyz), Pose(position_m=(0, 0, 0.1)))
        assert np.allclose((p.x, p.y, p.z), flange.position_m)
    capsules = sum(g.kind == "capsule" or g.kind == "cylinder" for gs in ARM.geoms.values() for g in gs)
    assert len(e.spheres) == 4 * 2 * capsules
    assert {(m.key, m.value) for m in e.metadata} >= {("goal_id", "g1"), ("segments", "MoveFree[0-19]")}
    validate("foxglove.SceneUpdate", as_json(msg))
    cleared = adapters.clear_scene(NOW)
    assert cleared.entities == () and cleared.deletions[0].type == 1
    with pytest.raises(ValueError, match="no points"):
        adapters.plan_scene(ARM, _plan(), "g2", NOW)


def test_errors_progress_and_skill_outcomes_become_logs_with_levels() -> None:
    err = adapters.log_of_error(Error(code="unknown_object", message="no flask_Z", object_id="flask_Z",
                                      service="planner"), NOW)
    assert (err.level, err.name) == (4, "planner") and err.message == "[unknown_object] no flask_Z object=flask_Z"
    prog = adapters.log_of_run_progress(RunProgress(run_id="r1", step=2, operator="Stir", phase="plan",
                                                    elapsed_s=3.25), NOW)
    assert (prog.level, prog.name, prog.message) == (2, "executive", "r1 step 2 Stir plan at 3.2 s")
    failed = adapters.log_of_skill_done(SkillDone(goal_id="g", skill="execute", ok=False,
                                                  error=Error(code="execution_failed", message="contact")), NOW)
    assert failed.level == 4 and "failed: [execution_failed] contact" in failed.message
    for log in (err, prog, failed):
        validate("foxglove.Log", as_json(log))


def test_scale_and_hotplate_readings_become_plottable_numbers() -> None:
    s = adapters.scale_plot(ScaleRaw(header=Header(stamp_ns=9), mass_g=12.34, stable=True), NOW)
    assert (s.mass_g, s.stable, s.header.stamp_ns, s.timestamp.sec) == (12.34, True, 9, NOW // 10**9)
    h = adapters.hotplate_plot(HotplateRaw(header=Header(), plate_temp_c=61.5, setpoint_c=None, stirrer_rpm=300.0,
                                           rpm_setpoint=300.0, vessel_on_plate="flask_B", stirring=True), NOW)
    assert (h.temp_c, h.setpoint_c, h.rpm) == (61.5, None, 300.0)


def test_a_message_that_breaks_the_published_schema_is_caught() -> None:
    bad = as_json(adapters.clear_scene(NOW))
    bad["deletions"][0]["timestamp"]["nsec"] = 2_000_000_000  # nsec must be < 1e9
    with pytest.raises(jsonschema.ValidationError):
        validate("foxglove.SceneUpdate", bad)
    assert isinstance(adapters.clear_scene(NOW), SceneUpdate)


def test_the_viz_config_names_the_variable_it_refuses() -> None:
    from services.runtime.config import ConfigError
    from services.viz.service import VizConfig

    assert VizConfig.from_env({}) == VizConfig(tf_hz=20.0, image_format="jpeg", jpeg_quality=85)
    assert VizConfig.from_env({"AUTOCHEM_VIZ_TF_HZ": "12", "AUTOCHEM_VIZ_IMAGE_FORMAT": "png"}).tf_hz == 12.0
    for env, name in (({"AUTOCHEM_VIZ_TF_HZ": "5"}, "AUTOCHEM_VIZ_TF_HZ must be in"),
                      ({"AUTOCHEM_VIZ_TF_HZ": "fast"}, "AUTOCHEM_VIZ_TF_HZ='fast' is not a number"),
                      ({"AUTOCHEM_VIZ_IMAGE_FORMAT": "gif"}, "AUTOCHEM_VIZ_IMAGE_FORMAT must be one of jpeg, png"),
                      ({"AUTOCHEM_VIZ_JPEG_QUALITY": "0"}, "AUTOCHEM_VIZ_JPEG_QUALITY must be in")):
        with pytest.raises(ConfigError, match=name):
            VizConfig.from_env(env)
