"""Final, independent collision check of a trajectory with python-fcl against the World State.

The robot is the same sphere model without the planning inflation; the held object is its true
primitive (cylinder or box) rather than the planner's spheres; obstacles are the World State's
boxes and cylinders (and the tools hanging in the rack), at their true size. The held object may
touch its support (fcl counts touching as no collision), so it is shrunk by ``touch_tol_m`` along
its axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np
import torch

from services.planner.geometry import G_GRIP, G_TIP, G_TOOL, GROUP_NAMES, INFLATE_M
from services.planner.robot import RobotModel
from services.planner.world import Body, Scene, pose_to_T, table_box


@dataclass(frozen=True)
class Waypoint:
    """One configuration to check. q: (6,) rad; held: the held object and T_tcp_obj (4, 4), or None;
    poses: current T_base_obj of objects the plan has moved (others stay where the World State says);
    absent: objects that are not obstacles at this waypoint (a tool being coupled); reach: objects
    the tool's gripping part may touch here (the grasp target on the approach), which the rest of
    the robot must still clear."""

    q: np.ndarray
    held: tuple[Body, np.ndarray] | None
    poses: dict[str, np.ndarray]
    absent: frozenset[str] = frozenset()
    reach: frozenset[str] = frozenset()
    reach_tool: bool = False  # the housing too may reach around ``reach`` (a rack slot's neighbours)


def _geom(o: Body, shrink_z: float = 0.0) -> fcl.CollisionGeometry:
    if o.primitive == "cylinder":
        return fcl.Cylinder(o.radius_m, max(o.height_m - shrink_z, 1e-4))
    sx, sy, sz = o.size_m
    return fcl.Box(sx, sy, max(sz - shrink_z, 1e-4))


_NAMES: dict[int, tuple[str, fcl.CollisionGeometry]] = {}


def penetration_m(a: Body, b: Body) -> float:
    """How deep (m) the exact shapes of ``a`` and ``b`` (no margin) reach into each other; 0 when they
    are apart or only touch."""
    oa, ob = (fcl.CollisionObject(_geom(o), fcl.Transform(*_rt(o))) for o in (a, b))
    res = fcl.CollisionResult()
    fcl.collide(oa, ob, fcl.CollisionRequest(num_max_contacts=1, enable_contact=True), res)
    return float(res.contacts[0].penetration_depth) if res.is_collision and res.contacts else 0.0


def _rt(o: Body) -> tuple[np.ndarray, np.ndarray]:
    T = pose_to_T(o.pose, torch.float64).numpy()
    return T[:3, :3], T[:3, 3]


def _obj(g: fcl.CollisionGeometry, T: np.ndarray, name: str = "") -> fcl.CollisionObject:
    """A collision object; fcl contacts refer to geometries, so remember each geometry's name
    (and keep the geometry alive so that its id stays unique)."""
    _NAMES[id(g)] = (name, g)
    return fcl.CollisionObject(g, fcl.Transform(T[:3, :3], T[:3, 3]))


def _name(g: object) -> str:
    entry = _NAMES.get(id(g))
    return entry[0] if entry else "?"


def first_collision(robot: RobotModel, world: Scene, path: list[Waypoint], touch_tol_m: float = 2e-3) -> str | None:
    """None when every waypoint is free, else 'waypoint i: A hits B'.

    Uses fcl's broadphase (DynamicAABBTreeCollisionManager): the obstacles are rebuilt only when
    the set of moved-object poses or the held object changes, the robot bodies are moved per waypoint.
    """
    tT, th = table_box(torch.float64)
    _NAMES.clear()
    static: list[tuple[str, fcl.CollisionObject]] = [("table", _obj(fcl.Box(*(2 * th).tolist()), tT.numpy(), "table"))]
    for e in world.equipment:
        static.append((e.id, _obj(_geom(e), pose_to_T(e.pose, torch.float64).numpy(), e.id)))
    objs = {o.id: o for o in world.objects}
    sph = robot.spheres
    radii = (sph.radius.double() - INFLATE_M).clamp_min(1e-3).tolist()
    eye = np.eye(4)
    spheres = [_obj(fcl.Sphere(r), eye, f"robot {GROUP_NAMES[int(g)]} sphere {j}") for j, (r, g) in
               enumerate(zip(radii, sph.group.tolist(), strict=True))]
    # body spheres meet everything; the grip's spheres skip what the grip may reach around and the
    # table, where the fingers' corner points stand in for them (those meet the table only)
    kinds = {G_GRIP: "grip", G_TIP: "tip", G_TOOL: "tool"}
    kind = [kinds.get(g, "body") for g in sph.group.tolist()]
    env_key: tuple[object, ...] | None = None
    envs: dict[str, fcl.DynamicAABBTreeCollisionManager] = {}
    held_obj: fcl.CollisionObject | None = None
    for i, wp in enumerate(path):
        held_id = wp.held[0].id if wp.held else ""
        key = (held_id, wp.absent, wp.reach, wp.reach_tool, tuple(sorted((k, v.tobytes()) for k, v in wp.poses.items())))
        if key != env_key:
            env_key = key
            obstacles = list(static)
            for oid, o in objs.items():
                if oid == held_id or oid in wp.absent:
                    continue
                T = wp.poses.get(oid, pose_to_T(o.pose, torch.float64).numpy())
                obstacles.append((oid, _obj(_geom(o), T, oid)))
            envs = {
                "body": _manager([ob for _, ob in obstacles]),
                "tool": _manager([ob for oid, ob in obstacles if not (wp.reach_tool and oid in wp.reach)]),
                "tip": _manager([ob for oid, ob in obstacles if oid == "table"]),
                "grip": _manager([ob for oid, ob in obstacles if oid not in wp.reach and oid != "table"]),
            }
            held_obj = None
            if wp.held is not None:
                held_obj = _obj(_geom(wp.held[0], touch_tol_m), eye, wp.held[0].id)
        frames = robot.frames(torch.as_tensor(wp.q, dtype=robot.kin.dtype, device=robot.device)).double().cpu()
        centers = robot.centers(frames).numpy()
        parts: dict[str, list[fcl.CollisionObject]] = {"body": [], "tool": [], "tip": [], "grip": []}
        for o, c, k in zip(spheres, centers, kind, strict=True):
            o.setTranslation(c)
            parts[k].append(o)
        if held_obj is not None and wp.held is not None:
            T_obj = frames[7].numpy() @ wp.held[1]
            held_obj.setTransform(fcl.Transform(T_obj[:3, :3], T_obj[:3, 3]))
            parts["body"].append(held_obj)
        for k, group in parts.items():
            if not group:
                continue
            world_env = envs[k]
            cd = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=1, enable_contact=True))
            _manager(group).collide(world_env, cd, fcl.defaultCollisionCallback)
            if cd.result.is_collision:
                c = cd.result.contacts[0]
                return f"waypoint {i}: {_name(c.o1)} hits {_name(c.o2)}"
    return None


def _manager(objects: list[fcl.CollisionObject]) -> fcl.DynamicAABBTreeCollisionManager:
    m = fcl.DynamicAABBTreeCollisionManager()
    m.registerObjects(objects)
    m.setup()
    return m
