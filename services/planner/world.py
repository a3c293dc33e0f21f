"""The World State as torch obstacles: the table and equipment as boxes, labware as boxes or cylinders."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from models import load_layout
from schemas.base import Pose
from schemas.planner import ObjectState, WorldState
from services.planner.geometry import sdf_box, sdf_cylinder
from services.planner.se3 import make_T, quat_to_R

TABLE_ID = "table"


def pose_to_T(pose: Pose, dtype: torch.dtype = torch.float32) -> Tensor:
    """schemas Pose (T_base_obj) -> (4, 4). Raises ValueError for a frame other than base."""
    if pose.frame != "base":
        raise ValueError(f"pose frame {pose.frame!r}: the planner takes poses in the base frame")
    R = quat_to_R(torch.tensor(pose.quat_wxyz, dtype=torch.float64))
    return make_T(R, torch.tensor(pose.position_m, dtype=torch.float64)).to(dtype)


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


def table_box(dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """The table slab below z = 0 (its top): (4, 4) pose and (3,) half extents."""
    t = load_layout().table
    xr, yr = t["x_range_m"], t["y_range_m"]
    th = float(t["thickness_m"])  # type: ignore[arg-type]
    assert isinstance(xr, list) and isinstance(yr, list)
    T = torch.eye(4, dtype=dtype)
    T[:3, 3] = torch.tensor([(xr[0] + xr[1]) / 2, (yr[0] + yr[1]) / 2, float(t["top_z_m"]) - th / 2])  # type: ignore[arg-type]
    half = torch.tensor([(xr[1] - xr[0]) / 2, (yr[1] - yr[0]) / 2, th / 2], dtype=dtype)
    return T, half


def build_world(
    world: WorldState,
    exclude: set[str] | frozenset[str] = frozenset(),
    dtype: torch.dtype = torch.float32,
    inflate_m: float = 0.0,
) -> WorldTensors:
    """Static obstacles: the table, all equipment, and every object not in ``exclude``.

    Objects are inflated by ``inflate_m`` (DESIGN: non-target objects get a collision margin).
    """
    names: list[str] = [TABLE_ID]
    bT: list[Tensor] = []
    bh: list[Tensor] = []
    for e in world.equipment:
        names.append(e.id)
        bT.append(pose_to_T(e.pose, dtype))
        bh.append(torch.tensor(e.size_m, dtype=dtype) / 2)
    cyl: list[ObjectState] = []
    for o in world.objects:
        if o.id in exclude:
            continue
        if o.primitive == "box":
            names.append(o.id)
            bT.append(pose_to_T(o.pose, dtype))
            bh.append(torch.tensor(o.size_m, dtype=dtype) / 2 + inflate_m)
        else:
            cyl.append(o)
    names += [o.id for o in cyl]
    return WorldTensors(
        names=names,
        floor_z=float(load_layout().table["top_z_m"]),  # type: ignore[arg-type]
        box_T=torch.stack(bT) if bT else torch.zeros(0, 4, 4, dtype=dtype),
        box_half=torch.stack(bh) if bh else torch.zeros(0, 3, dtype=dtype),
        cyl_T=torch.stack([pose_to_T(o.pose, dtype) for o in cyl]) if cyl else torch.zeros(0, 4, 4, dtype=dtype),
        cyl_radius=torch.tensor([o.radius_m + inflate_m for o in cyl], dtype=dtype),
        cyl_height=torch.tensor([o.height_m + 2 * inflate_m for o in cyl], dtype=dtype),
    )


def object_by_id(world: WorldState, object_id: str) -> ObjectState:
    """The object with this id. Raises KeyError naming it and the known ids."""
    for o in world.objects:
        if o.id == object_id:
            return o
    raise KeyError(f"unknown object {object_id!r}; objects: {', '.join(o.id for o in world.objects)}")
