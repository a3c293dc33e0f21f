"""The World State as the planner sees it, and as torch obstacles.

``scene_from_request`` turns perception's ``schemas.perception.WorldState`` into a ``Scene`` of
``Body`` records (pose, primitive, opening radius from ``models/labware.json`` by kind, collision
margin), refusing a World State with errors or one that lacks an object the goal names. The stir
bar (untagged) comes from its registered home unless the World State lists it; the tools hanging
in the rack (every tool but the mounted one) are added as obstacles from ``models/lab_layout.json``.
``build_world`` then packs the table, equipment and objects into ``WorldTensors``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import torch
from torch import Tensor

from models import TOOL_NAMES, load_labware, load_layout, load_tools
from schemas.base import Error, Pose
from schemas.perception import ObjectState, WorldState
from schemas.planner import STIR_BAR_ID, Goal, MoveGoal, ParkGoal, RackGoal, StirGoal, TransferGoal
from services.planner.geometry import PAD_BELOW_TCP_M, PAD_HALF_WIDTH_M, PAD_THICKNESS_M, sdf_box, sdf_cylinder
from services.planner.se3 import make_T, quat_to_R

TABLE_ID = "table"
RACK_SUFFIX = "@rack"
# A hanging tool's outline, as the sim builds it (services/sim/tools.py; tools.json has no
# geometry): the coupling disc, the housing (the two-finger's is a 0.11 x 0.05 m box, so its
# corners reach hypot(0.055, 0.025)), and the open finger pads (geometry.py's pad figures).
# tests/planner/test_rack.py checks that the sim's tool geoms fit inside.
COUPLING_RADIUS_M = 0.04
HOUSING_RADIUS_M = {"two_finger": math.hypot(0.055, 0.025), "three_finger": 0.05, "suction": 0.012}

PrimitiveName = Literal["box", "cylinder"]


class RequestError(ValueError):
    """The request cannot be planned as given; ``error`` is the typed reply naming why."""

    def __init__(self, error: Error) -> None:
        super().__init__(error.message)
        self.error = error


@dataclass(frozen=True)
class Body:
    """One object or obstacle. pose: T_base_obj (frame at the primitive's centre, z along a
    cylinder's axis); ``size_m`` (full x, y, z) for boxes, ``radius_m``/``height_m`` for cylinders;
    ``opening_radius_m`` for vessels (0 when closed or unknown); ``inflate_m``: collision margin
    the planner adds on every side (0 for targets)."""

    id: str
    kind: str
    pose: Pose
    primitive: PrimitiveName
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    height_m: float = 0.0
    opening_radius_m: float = 0.0
    inflate_m: float = 0.0


@dataclass(frozen=True)
class Scene:
    """Movable objects (labware, the stir bar, hanging rack tools) and fixed equipment."""

    objects: tuple[Body, ...]
    equipment: tuple[Body, ...] = ()
    rack_tools: tuple[str, ...] = field(default=())


def pose_to_T(pose: Pose, dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu") -> Tensor:
    """schemas Pose (T_base_obj) -> (4, 4). Raises ValueError for a frame other than base."""
    if pose.frame != "base":
        raise ValueError(f"pose frame {pose.frame!r}: the planner takes poses in the base frame")
    R = quat_to_R(torch.tensor(pose.quat_wxyz, dtype=torch.float64))
    return make_T(R, torch.tensor(pose.position_m, dtype=torch.float64)).to(dtype=dtype, device=device)


def _body(o: ObjectState) -> Body:
    kinds = load_labware().kinds
    opening = kinds[o.kind].opening_radius_m if o.kind in kinds else 0.0
    p = o.primitive
    return Body(
        id=o.id,
        kind=o.kind,
        pose=o.pose,
        primitive=p.kind,
        size_m=p.size_m,
        radius_m=p.radius_m,
        height_m=p.height_m,
        opening_radius_m=opening,
        inflate_m=o.inflate_m,
    )


def stir_bar_body() -> Body:
    """The stir bar at its registered home (``labware.json`` ``stir_bar.home_m``), lying along x,
    as its bounding box."""
    bar = load_labware().stir_bar
    size = (2 * (bar.half_length_m + bar.radius_m), 2 * bar.radius_m, 2 * bar.radius_m)
    x, y = bar.home_m
    return Body(id=STIR_BAR_ID, kind="stir_bar", pose=Pose(position_m=(x, y, bar.radius_m)), primitive="box", size_m=size)


def hanging_tool(tool: str) -> Body:
    """The tool hanging in its rack slot (coupling face at the slot, pointing down) as a vertical
    cylinder that bounds its body and open fingers."""
    spec = load_tools().tools[tool]
    x, y, z = load_layout().rack_slot(tool)
    pads = math.hypot(spec.max_grip_width_m / 2 + PAD_THICKNESS_M, PAD_HALF_WIDTH_M) if spec.max_grip_width_m > 0 else 0.0
    r = max(COUPLING_RADIUS_M, HOUSING_RADIUS_M[tool], pads)
    h = spec.flange_to_tcp_m + PAD_BELOW_TCP_M
    pose = Pose(position_m=(x, y, z - h / 2))
    return Body(id=tool + RACK_SUFFIX, kind="tool", pose=pose, primitive="cylinder", radius_m=r, height_m=h)


def goal_objects(goal: Goal) -> tuple[tuple[str, str], ...]:
    """(field, object id) of every object the goal names."""
    if isinstance(goal, TransferGoal):
        return (("goal.from_vessel", goal.from_vessel), ("goal.to_vessel", goal.to_vessel))
    if isinstance(goal, MoveGoal):
        return (("goal.object_id", goal.object_id),)
    if isinstance(goal, StirGoal):
        return (("goal.vessel", goal.vessel),) + ((("goal.stir_bar", goal.stir_bar),) if goal.stir_bar else ())
    if isinstance(goal, RackGoal | ParkGoal):
        return ()
    raise TypeError(f"unknown goal type {type(goal).__name__}")


def scene_from_request(world: WorldState, goal: Goal, mounted_tool: str) -> Scene:
    """The planner's Scene. Raises RequestError: ``invalid_request`` naming the first object the
    World State could not localize, ``unknown_object`` naming an object the goal names that the
    World State lacks."""
    if world.errors:
        e = world.errors[0]
        names = ", ".join(x.object_id or x.message for x in world.errors)
        raise RequestError(
            Error(
                code="invalid_request",
                field="world.errors",
                object_id=e.object_id,
                message=f"the World State has {len(world.errors)} error(s) ({names}): {e.message}; "
                "the planner never plans on a World State with missing objects",
            )
        )
    objects = [_body(o) for o in world.objects]
    ids = {o.id for o in objects}
    for fld, oid in goal_objects(goal):
        if oid in ids:
            continue
        if oid == STIR_BAR_ID:
            objects.append(stir_bar_body())
            ids.add(oid)
            continue
        raise RequestError(
            Error(
                code="unknown_object",
                field=fld,
                object_id=oid,
                message=f"{fld} names {oid!r}, which is not in the World State; objects: {', '.join(sorted(ids)) or 'none'}",
            )
        )
    rack = tuple(t for t in TOOL_NAMES if t != mounted_tool)
    objects += [hanging_tool(t) for t in rack]
    equipment = tuple(
        Body(
            id=e.id,
            kind=e.kind,
            pose=e.pose,
            primitive=e.primitive.kind,
            size_m=e.primitive.size_m,
            radius_m=e.primitive.radius_m,
            height_m=e.primitive.height_m,
        )
        for e in world.equipment
    )
    return Scene(objects=tuple(objects), equipment=equipment, rack_tools=rack)


@dataclass
class WorldTensors:
    """Obstacles. Boxes: ``box_T`` (Ob, 4, 4), ``box_half`` (Ob, 3) m. Cylinders (axis local z):
    ``cyl_T`` (Oc, 4, 4), ``cyl_radius``/``cyl_height`` (Oc,) m. ``names`` lists boxes then cylinders.
    Poses may carry leading batch dims (per particle) as long as they broadcast with the points."""

    names: list[str]
    floor_z: float | None
    box_T: Tensor
    box_half: Tensor
    cyl_T: Tensor
    cyl_radius: Tensor
    cyl_height: Tensor

    @property
    def n(self) -> int:
        return len(self.names)

    def signed_distance(self, points: Tensor) -> Tensor:
        """points (..., P, 3) -> (..., P, O) signed distance (m) to every obstacle, boxes first."""
        parts = []
        if self.floor_z is not None:
            # the table top as a half-space: cheaper than a box and exact above the table
            parts.append((points[..., 2] - self.floor_z)[..., None])
        if self.box_half.shape[-2] > 0:
            parts.append(sdf_box(points, self.box_T, self.box_half))
        if self.cyl_radius.shape[-1] > 0:
            parts.append(sdf_cylinder(points, self.cyl_T, self.cyl_radius, self.cyl_height))
        if not parts:
            return points.new_full((*points.shape[:-1], 0), 0.0)
        if len(parts) > 1:
            shape = torch.broadcast_shapes(*(p.shape[:-1] for p in parts))
            parts = [p.expand(*shape, p.shape[-1]) for p in parts]
        return torch.cat(parts, -1)


def table_box(dtype: torch.dtype, device: torch.device | str = "cpu") -> tuple[Tensor, Tensor]:
    """The table slab below z = 0 (its top): (4, 4) pose and (3,) half extents."""
    t = load_layout().table
    xr, yr = t["x_range_m"], t["y_range_m"]
    th = float(t["thickness_m"])  # type: ignore[arg-type]
    assert isinstance(xr, list) and isinstance(yr, list)
    T = torch.eye(4, dtype=dtype, device=device)
    T[:3, 3] = torch.tensor([(xr[0] + xr[1]) / 2, (yr[0] + yr[1]) / 2, float(t["top_z_m"]) - th / 2])  # type: ignore[arg-type]
    half = torch.tensor([(xr[1] - xr[0]) / 2, (yr[1] - yr[0]) / 2, th / 2], dtype=dtype, device=device)
    return T, half


def build_world(
    scene: Scene,
    exclude: set[str] | frozenset[str] = frozenset(),
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> WorldTensors:
    """Static obstacles: the table, all equipment, and every object not in ``exclude``, each
    grown by its own ``inflate_m`` (DESIGN: non-target objects get a collision margin)."""
    names: list[str] = [TABLE_ID]
    bT: list[Tensor] = []
    bh: list[Tensor] = []
    cyl: list[Body] = []
    for o in (*scene.equipment, *(o for o in scene.objects if o.id not in exclude)):
        if o.primitive == "box":
            names.append(o.id)
            bT.append(pose_to_T(o.pose, dtype, device))
            bh.append(torch.tensor(o.size_m, dtype=dtype, device=device) / 2 + o.inflate_m)
        else:
            cyl.append(o)
    names += [o.id for o in cyl]
    return WorldTensors(
        names=names,
        floor_z=float(load_layout().table["top_z_m"]),  # type: ignore[arg-type]
        box_T=torch.stack(bT) if bT else torch.zeros(0, 4, 4, dtype=dtype, device=device),
        box_half=torch.stack(bh) if bh else torch.zeros(0, 3, dtype=dtype, device=device),
        cyl_T=torch.stack([pose_to_T(o.pose, dtype, device) for o in cyl])
        if cyl
        else torch.zeros(0, 4, 4, dtype=dtype, device=device),
        cyl_radius=torch.tensor([o.radius_m + o.inflate_m for o in cyl], dtype=dtype, device=device),
        cyl_height=torch.tensor([o.height_m + 2 * o.inflate_m for o in cyl], dtype=dtype, device=device),
    )


def object_by_id(scene: Scene, object_id: str) -> Body:
    """The object with this id. Raises KeyError naming it and the known ids."""
    for o in scene.objects:
        if o.id == object_id:
            return o
    raise KeyError(f"unknown object {object_id!r}; objects: {', '.join(o.id for o in scene.objects)}")


def exact_where_touching(scene: Scene, centres: Tensor, radii: Tensor) -> tuple[Scene, tuple[str, ...]]:
    """The scene with the collision margin dropped from every object that spheres ``centres``
    (S, 3) m of ``radii`` (S,) m already reach into, margin included; -> (scene, their ids).

    For the arm's start configuration: an arm that has just let go of an object (and could not
    park) starts within the margin perception gives it, and every motion out of there would
    otherwise violate robot-world from its first waypoint (seen in the Table 8 dry runs: four
    workflows failed so after a park found no plan). Objects are then planned with their exact
    shapes, as a plan's own targets are."""
    near: list[str] = []
    for o in scene.objects:
        if o.inflate_m <= 0:
            continue
        w = build_world(Scene(objects=(o,)), dtype=centres.dtype, device=centres.device)
        d = w.signed_distance(centres)[..., 1:] - radii[:, None]  # the table's column first
        if bool((d < 0).any()):
            near.append(o.id)
    if not near:
        return scene, ()
    objects = tuple(replace(o, inflate_m=0.0) if o.id in near else o for o in scene.objects)
    return replace(scene, objects=objects), tuple(near)
