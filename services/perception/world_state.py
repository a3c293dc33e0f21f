"""World State assembly (paper, Section III-C2): tag poses -> objects, equipment, grid.

Per validated tag, eq. 3 gives the object: ``T_base_obj = T_base_tag @ tT_o`` with the fixed
offset from the registry (``tags.T_tag_obj``). ``ObjectTracker`` keeps the most recent
validated pose of every object (the pose in effect between boundaries); ``ground`` builds the
``WorldState`` at a boundary and names, with an ``Error``, every expected object that no camera
validated within the boundary window, leaving it out of ``objects`` rather than reporting a
stale pose.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from models import CELLS, TOOL_NAMES, Layout, load_layout
from schemas.base import Error, Header
from schemas.perception import (
    EquipmentState,
    ObjectState,
    PoseSource,
    Primitive,
    WorldState,
    WorldStateRequest,
)
from services.perception.detect import tag_object_points
from services.perception.fusion import FusedTag, FusionRejected
from services.perception.geometry import F64, T_to_pose, axis_angle_R, make_T, rot_angle_deg
from services.perception.refine import refine_upright
from services.perception.tags import TagRegistry

SERVICE = "perception"


@dataclass(frozen=True)
class WorldStateConfig:
    """inflate_m: margin added on every side of a non-target's primitive. 10 mm covers the
        fused position error (sub-mm on synthetic frames, README) with room for the ~1-2 deg
        orientation error carried to a vessel's rim, and stays below the 15 mm spacing a
        gripper needs between neighbours.
    boundary_window_ns: a pose validated at most this long before the boundary's stamp counts
        as seen at the boundary (the few frames grabbed for it, at 10 Hz); older is stale.
    upright_snap_deg: an object whose measured tilt is below this is reported exactly upright
        (yaw kept), with its centre recomputed from the tag position: labware rests upright on
        the table between manipulations, and a small tag's tilt estimate (1-3 deg noise) is
        worse than that prior. A larger tilt is reported as measured (a toppled vessel).
    single_view_support_plane: a tag seen by one camera only is re-placed where its viewing
        ray meets the height at which the tag must be if its object stands upright on the table
        or on the equipment in its cell. A single small tag's PnP depth is off by centimetres
        (its apparent size, a fraction of a pixel); its direction is good to a fraction of a mm.
        Only applied together with the upright prior (measured tilt below upright_snap_deg).
    fused_support_plane: the same prior for a tag seen by two cameras: each view's ray is cut
        at that height and the two points are averaged with eq. 2's weights. On the sim's
        renders the triangulated centre was 0.35 mm median off, worse than one view on its
        plane (0.29 mm): the plane fixes the height exactly and leaves only the error across
        the rays, which two views then average.
    refine_single: fit an upright single view's (x, y, yaw) to its four corners under the
        support prior (``refine.refine_upright``), as fusion ``reprojection`` does with the eight
        corners of two views. The upright snap alone takes the yaw from PnP's tag normal, the
        worst-determined part of a small tag's pose; on the dev seeds 100-149 the fit took cam1's
        median rotation error from 0.24 to 0.21 deg. Applied to two views only when the fusion
        method is ``reprojection``, so ``eq2`` and ``triangulate`` keep their own rules.
    refine_single_max_sigma_px: ... but only for a view whose corners are this precise
        (``detect.CORNER_SIGMA_PX``: the apriltag refinement, not subpix). Four corners fix three
        parameters only through their absolute positions, so a corner bias that widens or narrows
        the tag becomes yaw: on the blurred synthetic frames (subpix corners, dev seeds 100-149)
        the fit took cam1's median rotation error from 0.25 to 0.88 deg. Two views are fitted
        whatever their corners, weighted by them: there the eight corners outvote the bias.
    """

    inflate_m: float = 0.01
    boundary_window_ns: int = 500_000_000
    upright_snap_deg: float = 10.0
    single_view_support_plane: bool = True
    fused_support_plane: bool = True
    refine_single: bool = True
    refine_single_max_sigma_px: float = 0.5


@dataclass(frozen=True)
class TrackedPose:
    """Most recent validated pose of one object: T_base_obj (4, 4), how and when it was seen."""

    object_id: str
    T_base_obj: F64
    source: PoseSource
    cameras: tuple[str, ...]
    seen_ns: int


def object_from_tag(T_base_tag: F64, T_obj_tag: F64, upright_snap_deg: float) -> F64:
    """Eq. 3: T_base_obj (4, 4) from a tag pose and the tag's mounting T_obj_tag (4, 4).

    With the upright prior (tilt < ``upright_snap_deg``) the rotation is yaw only, the yaw of
    the tag's normal (object +x), and the centre is placed behind the measured tag centre by
    the mounting offset under that rotation.
    """
    T = T_base_tag @ np.linalg.inv(T_obj_tag)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(T[2, 2])))))
    if tilt >= upright_snap_deg:
        return T
    n = T_base_tag[:3, 2]
    R = axis_angle_R((0.0, 0.0, 1.0), math.atan2(float(n[1]), float(n[0])))
    return make_T(R, T_base_tag[:3, 3] - R @ T_obj_tag[:3, 3])


def table_top_z_m(layout: Layout) -> float:
    """The table top's height in base (m). Raises ValueError if the layout lacks it."""
    top = layout.table.get("top_z_m")
    if not isinstance(top, (int, float)):
        raise ValueError("lab_layout.json: table.top_z_m is missing or not a number")
    return float(top)


def primitive_of(kind_name: str, registry: TagRegistry) -> Primitive:
    k = registry.labware.kinds[kind_name]
    if k.primitive == "cylinder":
        return Primitive(kind="cylinder", radius_m=k.radius_m, height_m=k.height_m)
    return Primitive(kind="box", size_m=k.size_m)


def equipment_states(layout: Layout) -> tuple[EquipmentState, ...]:
    """The layout's fixed equipment: a box on the table at its cell's centre, yaw 0."""
    out = []
    for name, eq in sorted(layout.equipment.items()):
        cx, cy = layout.grid.centre(eq.cell)
        sx, sy, sz = eq.size_m
        prim = (
            Primitive(kind="box", size_m=(sx, sy, sz))
            if eq.primitive == "box"
            else Primitive(kind="cylinder", radius_m=sx / 2, height_m=sz)
        )
        out.append(
            EquipmentState(
                id=name,
                kind=eq.kind,
                cell=eq.cell,
                pose=T_to_pose(make_T(np.eye(3), (cx, cy, sz / 2))),
                primitive=prim,
            )
        )
    return tuple(out)


class ObjectTracker:
    """The most recent validated pose of every object, updated frame by frame.

    ``update`` takes one frame pair's fusion result; ``last`` is the pose in effect between
    boundaries; ``ground`` assembles the World State at a boundary.
    """

    def __init__(
        self,
        registry: TagRegistry | None = None,
        layout: Layout | None = None,
        config: WorldStateConfig | None = None,
    ) -> None:
        self.registry = registry or TagRegistry()
        self.layout = layout or load_layout()
        self.config = config or WorldStateConfig()
        self._last: dict[str, TrackedPose] = {}
        self._rejected: dict[str, tuple[int, FusionRejected]] = {}
        self._equipment = equipment_states(self.layout)

    @property
    def inventory(self) -> tuple[str, ...]:
        """Every object validated at least once, sorted."""
        return tuple(sorted(self._last))

    def update(self, fused: Mapping[int, FusedTag | FusionRejected], stamp_ns: int) -> None:
        """Record one frame pair's results (sim time ``stamp_ns``). Unregistered tag ids are
        ignored (the detector already drops them); a rejection is kept to explain a miss."""
        for tag_id, res in fused.items():
            info = self.registry.by_id.get(tag_id)
            if info is None:
                continue
            if isinstance(res, FusionRejected):
                self._rejected[info.object_id] = (stamp_ns, res)
                continue
            T_tag = res.T_base_tag
            use_plane = (
                self.config.single_view_support_plane if len(res.cameras) == 1 else self.config.fused_support_plane
            )
            if use_plane and res.view_rays:
                T_tag = self._on_support_plane(info.object_id, T_tag, res.view_rays, res.weights)
            T = object_from_tag(T_tag, self.registry.T_obj_tag(info.object_id), self.config.upright_snap_deg)
            T = self._refined(info.object_id, T, res)
            src: PoseSource = "fused" if len(res.cameras) == 2 else "single"
            self._last[info.object_id] = TrackedPose(info.object_id, T, src, res.cameras, stamp_ns)

    def _refined(self, obj: str, T_base_obj: F64, res: FusedTag) -> F64:
        """The upright object pose refined by the joint corner reprojection error of its views
        (``refine.refine_upright``: x, y and yaw, the height kept from the support prior), for a
        single view when ``refine_single`` and for two views fused by ``reprojection``; any other
        pose is returned as it is (a tilted tag's fused pose already is the 6-DoF fit)."""
        upright = float(T_base_obj[2, 2]) >= 1 - 1e-9
        if len(res.cameras) == 1:
            wanted = self.config.refine_single and all(
                v.sigma_px <= self.config.refine_single_max_sigma_px for v in res.views
            )
        else:
            wanted = res.method == "reprojection"
        if not (upright and wanted and len(res.views) == len(res.cameras)):
            return T_base_obj
        T_obj_tag = self.registry.T_obj_tag(obj)
        corners = tag_object_points(self.registry.by_object[obj].side_m) @ T_obj_tag[:3, :3].T + T_obj_tag[:3, 3]
        return refine_upright(T_base_obj, corners, res.views)

    def _on_support_plane(
        self,
        obj: str,
        T_base_tag: F64,
        rays: tuple[tuple[F64, F64], ...],
        weights: tuple[float, ...],
    ) -> F64:
        """T_base_tag moved to the height the tag has on an upright object resting on its support
        (table top, or the equipment in the cell it lands in), along each viewing ray
        (origin (3,), a point (3,)); several rays give the weighted mean of their cuts."""
        kind = self.registry.kind(obj)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(T_base_tag[2, 1])))))
        if tilt >= self.config.upright_snap_deg:
            return T_base_tag
        if any(abs(float(pt[2] - o[2])) < 1e-6 for o, pt in rays):
            return T_base_tag
        above = kind.full_height_m / 2 + kind.tag_z_m
        table = table_top_z_m(self.layout)
        w = np.asarray(weights, dtype=np.float64)
        w = w / w.sum()

        def cut(z: float) -> F64:
            pts = [o + (pt - o) * (z - o[2]) / (pt[2] - o[2]) for o, pt in rays]
            return np.asarray(sum(wi * p for wi, p in zip(w, pts, strict=True)), dtype=np.float64)

        # Which support: each surface (the table, each piece of equipment) is a hypothesis that holds
        # when the object's centre (not its tag, a radius and a standoff toward the cameras) would
        # then stand over it; of those that hold, the one whose tag height is nearest the measured
        # one wins. Seen on the sim: deciding by the cell under the tag put a bottle on the table
        # beside the scale 35 mm high and 36 mm off along the ray (a suction grasp found nothing),
        # and deciding by the centre of the table cut missed a flask on the stirrer.
        T_tag_obj = np.linalg.inv(self.registry.T_obj_tag(obj))

        def centre(p: F64) -> F64:
            T = T_base_tag.copy()
            T[:3, 3] = p
            return (T @ T_tag_obj)[:2, 3]

        def over(eq_cell: str, size: tuple[float, float, float], c: F64) -> bool:
            ex, ey = self.layout.grid.centre(eq_cell)
            return abs(float(c[0]) - ex) <= size[0] / 2 and abs(float(c[1]) - ey) <= size[1] / 2

        equipment = self.layout.equipment.values()
        on_table = cut(table + above)
        c = centre(on_table)
        holds = [] if any(over(e.cell, e.size_m, c) for e in equipment) else [on_table]
        for e in equipment:
            p = cut(table + e.size_m[2] + above)
            if over(e.cell, e.size_m, centre(p)):
                holds.append(p)
        out = T_base_tag.copy()
        out[:3, 3] = min(holds, key=lambda p: abs(float(p[2] - T_base_tag[2, 3]))) if holds else on_table
        return out

    def last(self, object_id: str) -> TrackedPose | None:
        """The most recent validated pose of an object (None if never seen)."""
        return self._last.get(object_id)

    def _missing_error(self, obj: str, stamp_ns: int, request_id: str) -> Error:
        seen = self._last.get(obj)
        why = (
            "never seen" if seen is None else f"last validated {(stamp_ns - seen.seen_ns) / 1e9:.2f} s before"
        )
        rej = self._rejected.get(obj)
        if rej is not None and stamp_ns - rej[0] <= self.config.boundary_window_ns:
            why += f"; {rej[1].message}"
        return Error(
            code="unavailable",
            message=f"object {obj} is not localized by any camera at this boundary ({why})",
            field="objects",
            object_id=obj,
            service=SERVICE,
            request_id=request_id,
        )

    def ground(self, request: WorldStateRequest, stamp_ns: int) -> WorldState:
        """The World State at a boundary with sim time ``stamp_ns``.

        ``request.targets`` and ``request.required`` must be validated within
        ``boundary_window_ns``: one that is not gets an ``Error`` and no ObjectState, never a stale
        pose. Every other object seen before keeps its most recent validated pose (source
        ``tracked``): objects are stationary between manipulations by construction of the workflow
        (paper, Section V), and the arm standing where it just worked often hides a tag or two. The
        caller names in ``required`` every object it has moved since it last saw it, so a moved
        object is never reported where it used to be. An id not in the registry gets an
        ``unknown_object`` Error.
        """
        rid = request.header.request_id
        errors: list[Error] = []
        if request.mounted_tool is not None and request.mounted_tool not in TOOL_NAMES:
            errors.append(
                Error(
                    code="invalid_request",
                    field="mounted_tool",
                    service=SERVICE,
                    request_id=rid,
                    message=f"unknown tool {request.mounted_tool!r}; tools: {', '.join(TOOL_NAMES)}",
                )
            )
        expected = set(self._last) | set(request.targets) | set(request.required)
        for obj in sorted(set(request.targets) | set(request.required)):
            if obj not in self.registry.by_object:
                errors.append(
                    Error(
                        code="unknown_object",
                        message=f"object {obj} is not in the labware registry",
                        field="targets" if obj in request.targets else "required",
                        object_id=obj,
                        service=SERVICE,
                        request_id=rid,
                    )
                )
                expected.discard(obj)
        objects: list[ObjectState] = []
        strict = set(request.targets) | set(request.required)
        for obj in sorted(expected):
            tp = self._last.get(obj)
            fresh = tp is not None and 0 <= stamp_ns - tp.seen_ns <= self.config.boundary_window_ns
            if tp is None or (obj in strict and not fresh) or tp.seen_ns > stamp_ns:
                errors.append(self._missing_error(obj, stamp_ns, rid))
                continue
            source = tp.source if fresh else "tracked"
            info = self.registry.by_object[obj]
            target = obj in request.targets
            x, y = float(tp.T_base_obj[0, 3]), float(tp.T_base_obj[1, 3])
            objects.append(
                ObjectState(
                    id=obj,
                    kind=info.kind,
                    pose=T_to_pose(tp.T_base_obj),
                    primitive=primitive_of(info.kind, self.registry),
                    inflate_m=0.0 if target else self.config.inflate_m,
                    is_target=target,
                    cell=self.layout.grid.cell_at(x, y),
                    source=source,
                    cameras=tp.cameras,
                    seen_ns=tp.seen_ns,
                )
            )
        return WorldState(
            header=Header(stamp_ns=stamp_ns, request_id=rid),
            objects=tuple(objects),
            equipment=self._equipment,
            mounted_tool=request.mounted_tool,
            grid=grid_occupancy(objects, self.layout),
            errors=tuple(errors),
        )


def grid_occupancy(objects: list[ObjectState], layout: Layout) -> dict[str, str | None]:
    """G1..G12 -> the object whose centre lies in the cell (nearest the cell centre wins), or None."""
    grid: dict[str, str | None] = {c: None for c in CELLS}
    best: dict[str, float] = {}
    for o in objects:
        if o.cell is None:
            continue
        cx, cy = layout.grid.centre(o.cell)
        d = math.hypot(o.pose.position_m[0] - cx, o.pose.position_m[1] - cy)
        if o.cell not in best or d < best[o.cell]:
            best[o.cell], grid[o.cell] = d, o.id
    return grid


def pose_error(T_est: F64, T_true: F64) -> tuple[float, float]:
    """(position error mm, rotation error deg) between two (4, 4) poses."""
    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) * 1e3), rot_angle_deg(
        T_est[:3, :3], T_true[:3, :3]
    )
