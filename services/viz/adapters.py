"""Pure adapters: the project's typed messages -> Foxglove messages (``schemas.viz``).

Every function takes typed inputs and ``now_ns``, the Unix time (ns) to stamp the Foxglove
message with, and returns a typed Foxglove message; none touches the bus. Foxglove messages are
stamped on the wall clock, not sim time: the viewer orders messages and looks transforms up on
the log clock (receipt time), and the sim's clock runs at its own real-time factor, so sim-time
stamps would leave every entity looking for transforms that are minutes away.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import cv2
import numpy as np

from models import CELLS, Layout, Tools
from schemas.base import Error, Pose
from schemas.executive import RunProgress
from schemas.perception import ObjectState, Primitive, WorldState
from schemas.planner import PlanReply
from schemas.sim import FrameHeader, HotplateRaw, ScaleRaw, ToolState
from schemas.skills import SkillDone, SkillProgress
from schemas.viz import (
    DELETE_ALL,
    DELETE_MATCHING_ID,
    LOG_ERROR,
    LOG_INFO,
    Color,
    CompressedImage,
    CubePrimitive,
    CylinderPrimitive,
    FPose,
    FrameTransform,
    FrameTransforms,
    HotplatePlot,
    KeyValuePair,
    LinePrimitive,
    Log,
    Point3,
    Quaternion,
    ScalePlot,
    SceneEntity,
    SceneEntityDeletion,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Time,
    Vector3,
)
from services.viz.frames import BASE, FLANGE, TCP, rotate
from services.viz.robot import ArmModel, LinkGeom

ARM_COLOR = Color(r=0.85, g=0.85, b=0.88, a=1.0)
TOOL_COLOR = Color(r=0.35, g=0.35, b=0.4, a=1.0)
CELL_COLOR = Color(r=0.2, g=0.5, b=0.9, a=0.15)
EQUIPMENT_COLOR = Color(r=0.3, g=0.3, b=0.3, a=0.9)
LABWARE_COLOR = Color(r=0.6, g=0.85, b=1.0, a=0.6)
TARGET_COLOR = Color(r=1.0, g=0.65, b=0.1, a=0.7)
TABLE_COLOR = Color(r=0.55, g=0.45, b=0.35, a=1.0)
LABEL_COLOR = Color(r=1.0, g=1.0, b=1.0, a=1.0)
PATH_COLOR = Color(r=0.1, g=0.9, b=0.3, a=1.0)
SWEPT_COLOR = Color(r=0.1, g=0.9, b=0.3, a=0.12)
CELL_THICKNESS_M = 0.002
TOOL_RADIUS_M = 0.03
LABEL_LIFT_M = 0.04
SWEPT_POSES = 12
"""How many of a plan's waypoints get the arm's swept spheres: enough to see the corridor, few
enough that a viewer draws them at once."""


def stamp(ns: int) -> Time:
    """Unix ns -> foxglove time. Raises ValueError for a negative time."""
    if ns < 0:
        raise ValueError(f"a timestamp must be >= 0 ns, got {ns}")
    return Time(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def quat(wxyz: tuple[float, float, float, float]) -> Quaternion:
    """(w, x, y, z) -> foxglove {x, y, z, w}."""
    w, x, y, z = wxyz
    return Quaternion(x=x, y=y, z=z, w=w)


def vec(p: Iterable[float]) -> Vector3:
    x, y, z = p
    return Vector3(x=float(x), y=float(y), z=float(z))


def fpose(p: Pose) -> FPose:
    """A project Pose (position_m, quat_wxyz) -> foxglove.Pose (position, orientation{x,y,z,w})."""
    return FPose(position=vec(p.position_m), orientation=quat(p.quat_wxyz))


def transform(parent: str, child: str, p: Pose, now_ns: int) -> FrameTransform:
    """T_parent_child as a foxglove.FrameTransform."""
    return FrameTransform(timestamp=stamp(now_ns), parent_frame_id=parent, child_frame_id=child,
                          translation=vec(p.position_m), rotation=quat(p.quat_wxyz))


def arm_transforms(arm: ArmModel, q_rad: tuple[float, ...], now_ns: int) -> tuple[FrameTransform, ...]:
    """base -> every link for joints ``q_rad`` (rad), and link6 -> flange."""
    out = [transform(BASE, lp.name, Pose(position_m=lp.pos_m, quat_wxyz=lp.quat_wxyz), now_ns)
           for lp in arm.link_poses(q_rad)]
    out.append(transform(arm.flange_link, FLANGE,
                         Pose(position_m=arm.flange_pos_m, quat_wxyz=arm.flange_quat_wxyz), now_ns))
    return tuple(out)


def frame_transforms(arm: ArmModel, q_rad: tuple[float, ...], tool: ToolState | None,
                     objects: Mapping[str, tuple[str, Pose]], now_ns: int) -> FrameTransforms:
    """The arm's links and flange, the tool centre point (``tcp`` in ``base``, from the tool state)
    and every object (id -> (parent frame, T_parent_obj)) in one message."""
    tfs = list(arm_transforms(arm, q_rad, now_ns))
    if tool is not None:
        tfs.append(transform(BASE, TCP, tool.T_base_tcp, now_ns))
    tfs.extend(transform(parent, oid, p, now_ns) for oid, (parent, p) in sorted(objects.items()))
    return FrameTransforms(transforms=tuple(tfs))


def compressed_image(header: FrameHeader, rgb: bytes, now_ns: int, *, fmt: str = "jpeg",
                     jpeg_quality: int = 85) -> CompressedImage:
    """A camera frame (rgb8, row-major, top row first) as a JPEG or PNG. Raises ValueError when
    the bytes do not match the header's size or the format is neither."""
    n = header.width_px * header.height_px * 3
    if len(rgb) != n:
        raise ValueError(f"{header.camera}: {len(rgb)} bytes for a {header.width_px}x{header.height_px} rgb8 "
                         f"frame, expected {n}")
    bgr = cv2.cvtColor(np.frombuffer(rgb, np.uint8).reshape(header.height_px, header.width_px, 3), cv2.COLOR_RGB2BGR)
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [int(cv2.IMWRITE_JPEG_QUALITY), jpeg_quality])
    elif fmt == "png":
        ok, buf = cv2.imencode(".png", bgr)
    else:
        raise ValueError(f"image format must be jpeg or png, got {fmt!r}")
    if not ok:
        raise ValueError(f"{header.camera}: opencv could not encode the frame as {fmt}")
    return CompressedImage(timestamp=stamp(now_ns), frame_id=header.camera, data=buf.tobytes(),
                           format="jpeg" if fmt == "jpeg" else "png")


def _axis_pose(pos: tuple[float, float, float], wxyz: tuple[float, float, float, float]) -> FPose:
    return FPose(position=vec(pos), orientation=quat(wxyz))


def geom_primitives(g: LinkGeom, color: Color) -> tuple[tuple[CylinderPrimitive, ...], tuple[SpherePrimitive, ...]]:
    """A link geom as foxglove primitives in its link's frame: a cylinder of the geom's radius and
    length, plus for a capsule a sphere at each end."""
    d = 2 * g.radius_m
    cyl = CylinderPrimitive(pose=_axis_pose(g.pos_m, g.quat_wxyz), size=Vector3(x=d, y=d, z=2 * g.half_length_m),
                            color=color)
    if g.kind == "cylinder":
        return (cyl,), ()
    axis = rotate(g.quat_wxyz, (0.0, 0.0, g.half_length_m))
    ends = tuple(SpherePrimitive(pose=FPose(position=vec(np.add(g.pos_m, s * np.asarray(axis)))),
                                 size=Vector3(x=d, y=d, z=d), color=color) for s in (-1.0, 1.0))
    return (cyl,), ends


def robot_scene(arm: ArmModel, tool: ToolState | None, tools: Tools, now_ns: int) -> SceneUpdate:
    """One entity per arm link, attached to the link's frame, and the mounted tool as a cylinder
    from the flange to its tool centre point (``flange_to_tcp_m``)."""
    t = stamp(now_ns)
    entities = []
    for link in arm.links:
        cyls: list[CylinderPrimitive] = []
        sphs: list[SpherePrimitive] = []
        for g in arm.geoms[link]:
            c, s = geom_primitives(g, ARM_COLOR)
            cyls.extend(c)
            sphs.extend(s)
        entities.append(SceneEntity(timestamp=t, frame_id=link, id=link, cylinders=tuple(cyls), spheres=tuple(sphs)))
    deletions: tuple[SceneEntityDeletion, ...] = ()
    if tool is not None and tool.mounted is not None:
        length = tools.tools[tool.mounted].flange_to_tcp_m
        d = 2 * TOOL_RADIUS_M
        entities.append(SceneEntity(
            timestamp=t, frame_id=FLANGE, id="tool",
            cylinders=(CylinderPrimitive(pose=FPose(position=Vector3(x=0.0, y=0.0, z=length / 2)),
                                         size=Vector3(x=d, y=d, z=length), color=TOOL_COLOR),),
            texts=(TextPrimitive(pose=FPose(position=Vector3(x=0.0, y=0.0, z=length)), color=LABEL_COLOR,
                                 text=tool.mounted),)))
    else:
        deletions = (SceneEntityDeletion(timestamp=t, type=DELETE_MATCHING_ID, id="tool"),)
    return SceneUpdate(deletions=deletions, entities=tuple(entities))


def primitive_shapes(prim: Primitive, color: Color) -> tuple[tuple[CubePrimitive, ...], tuple[CylinderPrimitive, ...]]:
    """A World State primitive, centred on its own frame: a cylinder (size 2r, 2r, h) or a cube
    (``size_m``)."""
    centre = FPose(position=Vector3(x=0.0, y=0.0, z=0.0))
    if prim.kind == "cylinder":
        d = 2 * prim.radius_m
        return (), (CylinderPrimitive(pose=centre, size=Vector3(x=d, y=d, z=prim.height_m), color=color),)
    return (CubePrimitive(pose=centre, size=vec(prim.size_m), color=color),), ()


def _half_height(prim: Primitive) -> float:
    return (prim.height_m if prim.kind == "cylinder" else prim.size_m[2]) / 2


def _label(text: str, z: float) -> TextPrimitive:
    return TextPrimitive(pose=FPose(position=Vector3(x=0.0, y=0.0, z=z)), color=LABEL_COLOR, text=text)


def object_entity(obj: ObjectState, now_ns: int) -> SceneEntity:
    """A labware object, in its own frame (its id), with its id as a label above it."""
    cubes, cyls = primitive_shapes(obj.primitive, TARGET_COLOR if obj.is_target else LABWARE_COLOR)
    return SceneEntity(timestamp=stamp(now_ns), frame_id=obj.id, id=f"object/{obj.id}", cubes=cubes,
                       cylinders=cyls, texts=(_label(obj.id, _half_height(obj.primitive) + LABEL_LIFT_M),),
                       metadata=_meta(kind=obj.kind, cell=obj.cell or "", source=obj.source))


def _meta(**kv: str) -> tuple[KeyValuePair, ...]:
    return tuple(KeyValuePair(key=k, value=v) for k, v in kv.items())


def lab_entities(layout: Layout, now_ns: int) -> tuple[SceneEntity, ...]:
    """The fixed lab in ``base``: the table top, the 12 grid cells with their names, the stirrer
    and the scale (``models/lab_layout.json``; fixed equipment never moves)."""
    t = stamp(now_ns)
    tab = layout.table
    xr, yr = tab["x_range_m"], tab["y_range_m"]
    top, thick = float(tab["top_z_m"]), float(tab["thickness_m"])  # type: ignore[arg-type]
    assert isinstance(xr, list) and isinstance(yr, list)
    out = [SceneEntity(timestamp=t, frame_id=BASE, id="table", frame_locked=False, cubes=(CubePrimitive(
        pose=FPose(position=Vector3(x=(xr[0] + xr[1]) / 2, y=(yr[0] + yr[1]) / 2, z=top - thick / 2)),
        size=Vector3(x=xr[1] - xr[0], y=yr[1] - yr[0], z=thick), color=TABLE_COLOR),))]
    sx, sy = layout.grid.cell_size_m
    for cell in CELLS:
        cx, cy = layout.grid.centre(cell)
        out.append(SceneEntity(
            timestamp=t, frame_id=BASE, id=f"cell/{cell}", frame_locked=False,
            cubes=(CubePrimitive(pose=FPose(position=Vector3(x=cx, y=cy, z=top + CELL_THICKNESS_M / 2)),
                                 size=Vector3(x=sx * 0.96, y=sy * 0.96, z=CELL_THICKNESS_M), color=CELL_COLOR),),
            texts=(TextPrimitive(pose=FPose(position=Vector3(x=cx - sx * 0.4, y=cy, z=top + 0.005)),
                                 color=LABEL_COLOR, text=cell),)))
    for name, eq in sorted(layout.equipment.items()):
        cx, cy = layout.grid.centre(eq.cell)
        ex, ey, ez = eq.size_m
        centre = FPose(position=Vector3(x=cx, y=cy, z=top + ez / 2))
        cubes: tuple[CubePrimitive, ...] = ()
        cyls: tuple[CylinderPrimitive, ...] = ()
        if eq.primitive == "box":
            cubes = (CubePrimitive(pose=centre, size=Vector3(x=ex, y=ey, z=ez), color=EQUIPMENT_COLOR),)
        else:
            cyls = (CylinderPrimitive(pose=centre, size=Vector3(x=ex, y=ey, z=ez), color=EQUIPMENT_COLOR),)
        out.append(SceneEntity(timestamp=t, frame_id=BASE, id=f"equipment/{name}", frame_locked=False,
                               cubes=cubes, cylinders=cyls,
                               texts=(TextPrimitive(pose=FPose(position=Vector3(x=cx, y=cy, z=top + ez + LABEL_LIFT_M)),
                                                    color=LABEL_COLOR, text=name),)))
    return tuple(out)


def world_scene(world: WorldState | None, layout: Layout, now_ns: int) -> SceneUpdate:
    """The whole scene: everything earlier on the topic deleted, then the fixed lab and every
    object of ``world`` (None: the fixed lab alone, before perception has grounded anything)."""
    t = stamp(now_ns)
    objs = () if world is None else tuple(object_entity(o, now_ns) for o in world.objects)
    return SceneUpdate(deletions=(SceneEntityDeletion(timestamp=t, type=DELETE_ALL),),
                       entities=lab_entities(layout, now_ns) + objs)


def plan_scene(arm: ArmModel, plan: PlanReply, goal_id: str, now_ns: int,
               swept_poses: int = SWEPT_POSES) -> SceneUpdate:
    """The plan of a running goal in ``base``: the flange's path through every waypoint, and the
    arm's capsules as spheres (each capsule's two end spheres) at ``swept_poses`` waypoints
    spread over the plan. Raises ValueError for a plan without points."""
    if not plan.points:
        raise ValueError(f"plan of goal {goal_id!r} has no points")
    t = stamp(now_ns)
    path: list[Point3] = []
    spheres: list[SpherePrimitive] = []
    n = len(plan.points)
    swept = {round(i * (n - 1) / max(swept_poses - 1, 1)) for i in range(min(swept_poses, n))}
    for k, pt in enumerate(plan.points):
        poses = {lp.name: lp for lp in arm.link_poses(pt.q_rad)}
        last = poses[arm.flange_link]
        fx, fy, fz = np.add(last.pos_m, rotate(last.quat_wxyz, arm.flange_pos_m))
        path.append(Point3(x=float(fx), y=float(fy), z=float(fz)))
        if k not in swept:
            continue
        for link, geoms in arm.geoms.items():
            lp = poses[link]
            for g in geoms:
                d = 2 * g.radius_m
                for s in (-1.0, 1.0):
                    local = np.add(g.pos_m, s * np.asarray(rotate(g.quat_wxyz, (0.0, 0.0, g.half_length_m))))
                    c = np.add(lp.pos_m, rotate(lp.quat_wxyz, tuple(local)))
                    spheres.append(SpherePrimitive(pose=FPose(position=vec(c)), size=Vector3(x=d, y=d, z=d),
                                                   color=SWEPT_COLOR))
    line = LinePrimitive(pose=FPose(position=Vector3(x=0.0, y=0.0, z=0.0)), points=tuple(path), color=PATH_COLOR,
                         thickness=3.0)
    ops = " ".join(f"{s.operator}[{s.start}-{s.end}]" for s in plan.segments)
    return SceneUpdate(
        deletions=(SceneEntityDeletion(timestamp=t, type=DELETE_ALL),),
        entities=(SceneEntity(timestamp=t, frame_id=BASE, id="plan", frame_locked=False, lines=(line,),
                              spheres=tuple(spheres), metadata=_meta(goal_id=goal_id, segments=ops)),))


def clear_scene(now_ns: int) -> SceneUpdate:
    """Delete every entity on the topic (a plan whose goal ended)."""
    return SceneUpdate(deletions=(SceneEntityDeletion(timestamp=stamp(now_ns), type=DELETE_ALL),))


def log_of_error(err: Error, now_ns: int) -> Log:
    """A service's ``event/error`` as an ERROR log line named by the service."""
    where = "".join(f" {k}={v}" for k, v in (("field", err.field), ("object", err.object_id), ("step", err.step))
                    if v is not None)
    return Log(timestamp=stamp(now_ns), level=LOG_ERROR, message=f"[{err.code}] {err.message}{where}",
               name=err.service or "unknown")


def log_of_run_progress(p: RunProgress, now_ns: int) -> Log:
    step = f"step {p.step} {p.operator}".strip() if p.step else "run"
    detail = f": {p.detail}" if p.detail else ""
    return Log(timestamp=stamp(now_ns), level=LOG_INFO, name="executive",
               message=f"{p.run_id} {step} {p.phase} at {p.elapsed_s:.1f} s{detail}")


def log_of_skill_progress(p: SkillProgress, now_ns: int) -> Log:
    frac = "" if p.fraction is None else f" {100 * p.fraction:.0f} %"
    return Log(timestamp=stamp(now_ns), level=LOG_INFO, name="skills",
               message=f"{p.skill} {p.goal_id}{frac} {p.detail}".rstrip())


def log_of_skill_done(d: SkillDone, now_ns: int) -> Log:
    if d.ok:
        return Log(timestamp=stamp(now_ns), level=LOG_INFO, name="skills",
                   message=f"{d.skill} {d.goal_id} done in {d.result.duration_s:.2f} s")
    err = d.error
    why = f"[{err.code}] {err.message}" if err is not None else "no error given"
    return Log(timestamp=stamp(now_ns), level=LOG_ERROR, name="skills", message=f"{d.skill} {d.goal_id} failed: {why}")


def scale_plot(s: ScaleRaw, now_ns: int) -> ScalePlot:
    return ScalePlot(header=s.header, timestamp=stamp(now_ns), mass_g=s.mass_g, stable=s.stable)


def hotplate_plot(h: HotplateRaw, now_ns: int) -> HotplatePlot:
    return HotplatePlot(header=h.header, timestamp=stamp(now_ns), temp_c=h.plate_temp_c, setpoint_c=h.setpoint_c,
                        rpm=h.stirrer_rpm, rpm_setpoint=h.rpm_setpoint)
