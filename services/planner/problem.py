"""Operator skeletons as a keyframe program over per-particle parameters.

A ``Problem`` holds, for B particles:
- ``params``: continuous parameters (grasp approach angle and height, placement xy and yaw, pour
  direction, ...), each (B,), plus fixed discrete choices (SidePick yaw);
- ``keyframes``: named TCP targets ``T_base_tcp`` (B, 4, 4), functions of the parameters;
- ``segments``: motions between keyframes (index 0 is the fixed start configuration), each with its
  operator label, the held object (if any), whether the upright constraint applies at every
  waypoint, how many free via configurations it gets, and the objects that are obstacles then.

Blocks (``add_pick``, ``add_pour``, ``add_place``, ``add_drop``; the rack's in ``rack.py``) append
keyframes and segments; ``skeletons.SKELETONS`` maps each goal type to the blocks it is made of.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from models import load_layout
from schemas.planner import MoveGoal, OperatorName, StirGoal, TransferGoal
from services.planner.geometry import PAD_BELOW_TCP_M
from services.planner.se3 import axis_angle, make_T, rot_x, rot_z, trans
from services.planner.world import Body, Scene, object_by_id, pose_to_T

Params = dict[str, Tensor]
PoseFn = Callable[[Params], Tensor]

SIDE_YAWS = (-math.pi / 2, -math.pi / 2.5, math.pi / 2.5, math.pi / 2)  # paper eq. 5
SIDE_GRASP_DEPTH_M = 0.015  # TCP this far inside the vessel wall: the fingers embrace it
TOP_GRASP_DEPTH_M = 0.03
SUCTION_PRESS_M = 0.001  # the cup pressed this far onto the top face so that it touches (2 mm push a bottle into the table)
APPROACH_M = 0.08
LIFT_M = 0.10
POUR_CLEARANCE_M = 0.02
POUR_TILT_DEG = 75.0
POUR_STEP_DEG = 1.0
DROP_CLEARANCE_M = 0.02
TIP_CLEARANCE_M = 0.003
TAG_YAW_SLACK_RAD = math.radians(20.0)
GRASP_MODE = {"two_finger": "side", "three_finger": "top", "suction": "suction"}


@dataclass
class Held:
    """A held object: its fixed grasp ``T_tcp_obj`` (B, 4, 4), its footprint radius and height (m),
    and its collision spheres ``sphere_centers`` (n, 3) m in the object frame with ``sphere_radii`` (n,) m."""

    object_id: str
    radius_m: float
    height_m: float
    T_tcp_obj: PoseFn
    sphere_centers: Tensor
    sphere_radii: Tensor


def object_spheres(o: Body, dtype: torch.dtype, device: torch.device | str = "cpu") -> tuple[Tensor, Tensor]:
    """Collision spheres of an object, in its frame -> (centres (n, 3) m, radii (n,) m).

    A cylinder: spheres of its radius along its axis. A box: a grid of spheres of its smallest half
    extent r, no more than r apart, which leaves its edges up to (sqrt(2) - 1) r and its corners up
    to (sqrt(3) - 1) r uncovered (22 mm for the 12 x 12 x 6 cm box: the final fcl check turned
    down every plan that carried it close over the scale), so points of radius 0 along its twelve
    edges, no more than r / 2 apart, corners included, complete it."""
    if o.primitive == "cylinder":
        half = (0.0, 0.0, max(o.height_m / 2 - o.radius_m, 0.0))
        r = o.radius_m
    else:
        r = min(o.size_m) / 2
        half = tuple(max(s / 2 - r, 0.0) for s in o.size_m)  # type: ignore[assignment]
    axes = [
        torch.linspace(-h, h, max(1, math.ceil(2 * h / r) + 1) if h > 0 else 1, dtype=dtype, device=device) for h in half
    ]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    radii = torch.full((len(grid),), r, dtype=dtype, device=device)
    if o.primitive == "cylinder":
        return grid, radii
    edges = _box_edge_points(o.size_m, r / 2, dtype, device)
    return torch.cat([grid, edges]), torch.cat([radii, edges.new_zeros(len(edges))])


def _box_edge_points(size: tuple[float, float, float], spacing: float, dtype: torch.dtype,
                     device: torch.device | str) -> Tensor:
    """Points along the twelve edges of a box of ``size`` centred at the origin, corners once each."""
    h = torch.tensor(size, dtype=dtype, device=device) / 2
    pts = []
    for axis in range(3):
        n = max(2, math.ceil(2 * float(h[axis]) / spacing) + 1)
        t = torch.linspace(-float(h[axis]), float(h[axis]), n, dtype=dtype, device=device)
        others = [a for a in range(3) if a != axis]
        for sa in (-1.0, 1.0):
            for sb in (-1.0, 1.0):
                p = torch.zeros(n, 3, dtype=dtype, device=device)
                p[:, axis] = t
                p[:, others[0]] = sa * h[others[0]]
                p[:, others[1]] = sb * h[others[1]]
                pts.append(p)
    return torch.unique(torch.cat(pts).round(decimals=9), dim=0)


@dataclass
class Dynamic:
    """An object that this plan moves, as an obstacle at a parameter-dependent pose."""

    obj: Body
    T_base_obj: PoseFn


@dataclass
class SegmentSpec:
    operator: OperatorName
    start: int
    end: int
    held: Held | None
    upright: bool
    n_via: int
    dynamic: list[Dynamic]
    object_id: str = ""
    # a straight Cartesian line of the TCP between its ends (Dock, Retreat): the final trajectory
    # follows it through IK; the optimiser sees its joint-linear chord (a few mm off over 0.1 m)
    cartesian: bool = False
    # objects that are not there during this motion (the tool being coupled at the coupling face)
    absent: frozenset[str] = frozenset()
    # obstacles the tool's gripping part may reach around (the grasp target on the approach, the
    # released object on the retreat): every other robot sphere keeps clear of them
    reach: list[Dynamic] = field(default_factory=list)
    # the whole mounted tool, housing included, may reach around ``reach`` (a slot's neighbours)
    reach_tool: bool = False
    # a rotation about this fixed point (the pour lip over the target's opening, base frame): the
    # final trajectory follows it through IK in POUR_STEP_DEG steps; the optimiser sees the chord
    pivot: tuple[float, float, float] | None = None
    tilt_deg: float = 0.0  # the tilt about the pivot at the segment's end


@dataclass
class RegionTerm:
    """xy (B, 2) of a placement must lie in the rectangle centre +- half (m)."""

    name: str
    xy: Callable[[Params], Tensor]
    center: tuple[float, float]
    half: tuple[float, float]


@dataclass
class SupportTerm:
    """At keyframe ``kf`` the held object's base must rest on a support face (stability)."""

    kf: int
    center: tuple[float, float]
    half: tuple[float, float]
    top_z: float
    footprint_r: float
    held: Held


@dataclass
class Block:
    """One operator block's share of the program: ranges into params (insertion order), keyframes,
    segments, regions and supports. The sequential baseline binds blocks one after another."""

    name: str
    params_start: int
    kf_start: int
    seg_start: int
    reg_start: int
    sup_start: int
    params_end: int = 0
    kf_end: int = 0
    seg_end: int = 0
    reg_end: int = 0
    sup_end: int = 0


@dataclass
class Problem:
    B: int
    dtype: torch.dtype
    generator: torch.Generator
    world: Scene
    tool: str
    device: torch.device = torch.device("cpu")
    # the first keyframe takes the IK branch nearest the start configuration (a straight move
    # out of the start pose) instead of a random one
    seed_from_start: bool = False
    # or the IK branch nearest this configuration (6,) (the park goal names one)
    seed_near: Tensor | None = None
    params: Params = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    # how each sampled parameter is drawn: name -> n -> (n,) fresh values (constants have none)
    samplers: dict[str, Callable[[int], Tensor]] = field(default_factory=dict)
    keyframes: list[tuple[str, PoseFn]] = field(default_factory=list)
    segments: list[SegmentSpec] = field(default_factory=list)
    regions: list[RegionTerm] = field(default_factory=list)
    supports: list[SupportTerm] = field(default_factory=list)
    moved: set[str] = field(default_factory=set)
    poses: dict[str, PoseFn] = field(default_factory=dict)
    held: Held | None = None
    blocks: list[Block] = field(default_factory=list)
    cursor: int | None = None

    def begin_block(self, name: str) -> Block:
        b = Block(name, len(self.params), len(self.keyframes), len(self.segments), len(self.regions), len(self.supports))
        self.blocks.append(b)
        return b

    def end_block(self, b: Block) -> None:
        b.params_end, b.kf_end, b.seg_end = len(self.params), len(self.keyframes), len(self.segments)
        b.reg_end, b.sup_end = len(self.regions), len(self.supports)

    # ---- parameter helpers
    def uniform(self, name: str, lo: float, hi: float, bounded: bool = True) -> None:
        def draw(n: int) -> Tensor:
            # sampled on the CPU generator, then moved: the same particles on every device
            return (lo + (hi - lo) * torch.rand(n, generator=self.generator, dtype=self.dtype)).to(self.device)

        self.samplers[name] = draw
        self.params[name] = draw(self.B)
        if bounded:
            self.bounds[name] = (lo, hi)

    def choice(self, name: str, values: tuple[float, ...]) -> None:
        table = torch.tensor(values, dtype=self.dtype)

        def draw(n: int) -> Tensor:
            return table[torch.randint(len(values), (n,), generator=self.generator)].to(self.device)

        self.samplers["fixed:" + name] = draw
        self.params["fixed:" + name] = draw(self.B)

    def const(self, T: Tensor) -> PoseFn:
        Tc = T.to(dtype=self.dtype, device=self.device)
        return lambda P: Tc.expand(batch_of(P), 4, 4)

    def pose_of(self, object_id: str) -> PoseFn:
        if object_id in self.poses:
            return self.poses[object_id]
        return self.const(pose_to_T(object_by_id(self.world, object_id).pose, self.dtype, self.device))

    def dynamic_obstacles(self, exclude: str = "") -> list[Dynamic]:
        return [Dynamic(object_by_id(self.world, o), self.pose_of(o)) for o in sorted(self.moved) if o != exclude]

    def add_keyframe(self, name: str, fn: PoseFn) -> int:
        self.cursor = None
        self.keyframes.append((name, fn))
        return len(self.keyframes)  # index 0 is the start configuration

    def last(self) -> int:
        """The keyframe the next block starts from: the newest one, unless a block ended back at an
        earlier one (a pour returns to its pre-pour pose)."""
        return self.cursor if self.cursor is not None else len(self.keyframes)


def batch_of(P: Params) -> int:
    """The particle count of a parameter set (every parameter is (B,))."""
    return next(iter(P.values())).shape[0]


def select(P: Params, idx: Tensor) -> Params:
    """The particles ``idx`` of every parameter."""
    return {k: v[idx] for k, v in P.items()}


def _vec(P: Params, *xs: Tensor) -> Tensor:
    return torch.stack(list(xs), -1)


def add_pick(pb: Problem, object_id: str) -> None:
    """MoveFree to a pre-grasp, approach, grasp, lift straight up (Pick / SidePick)."""
    blk = pb.begin_block("pick")
    obj = object_by_id(pb.world, object_id)
    mode = GRASP_MODE[pb.tool]
    h = obj.height_m if obj.primitive == "cylinder" else obj.size_m[2]
    key = f"{object_id}:"
    dt = pb.dtype
    if mode == "side":
        if obj.primitive != "cylinder":
            raise ValueError(f"SidePick needs a cylinder; {object_id} is a {obj.primitive}")
        pb.uniform(key + "alpha", 0.0, 2 * math.pi, bounded=False)  # eq. 4
        pb.uniform(key + "tz", -h / 3, h / 3)  # eq. 6
        pb.choice(key + "yaw", SIDE_YAWS)
        rho = obj.radius_m - SIDE_GRASP_DEPTH_M
        # TCP z toward the axis; at yaw +-pi/2 the fingers (tool x) close horizontally around the
        # vessel, at +-pi/2.5 they are tilted 18 degrees from it
        R_base = torch.tensor([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], dtype=dt, device=pb.device)

        def T_obj_tcp(P: Params) -> Tensor:
            a, tz, y = P[key + "alpha"], P[key + "tz"], P["fixed:" + key + "yaw"]
            R = rot_z(a) @ R_base @ rot_z(y)
            return make_T(R, torch.stack([rho * torch.cos(a), rho * torch.sin(a), tz], -1))

        op: OperatorName = "SidePick"
    else:
        pb.uniform(key + "theta", 0.0, 2 * math.pi, bounded=False)
        depth = SUCTION_PRESS_M if mode == "suction" else min(TOP_GRASP_DEPTH_M, h / 3)
        # the pads reach PAD_BELOW_TCP_M past the TCP: a low object (the stir bar) is held by the
        # pads' lower ends, with the TCP high enough that the tips clear the surface it lies on
        z_tcp = h / 2 - depth if mode == "suction" else max(h / 2 - depth, PAD_BELOW_TCP_M + TIP_CLEARANCE_M - h / 2)
        flip = rot_x(torch.tensor(math.pi, dtype=dt, device=pb.device))

        def T_obj_tcp(P: Params) -> Tensor:
            th = P[key + "theta"]
            p = torch.zeros(th.shape[0], 3, dtype=dt, device=th.device)
            p[:, 2] = z_tcp
            return make_T(rot_z(th) @ flip, p)

        op = "Pick"
    T0 = pb.pose_of(object_id)
    back = trans(torch.tensor([0.0, 0.0, -APPROACH_M], dtype=dt, device=pb.device))
    up = trans(torch.tensor([0.0, 0.0, LIFT_M], dtype=dt, device=pb.device))
    start = pb.last()
    k_pre = pb.add_keyframe(key + "pregrasp", lambda P: T0(P) @ T_obj_tcp(P) @ back)
    k_grasp = pb.add_keyframe(key + "grasp", lambda P: T0(P) @ T_obj_tcp(P))
    k_lift = pb.add_keyframe(key + "lift", lambda P: up @ T0(P) @ T_obj_tcp(P))
    radius = obj.radius_m if obj.primitive == "cylinder" else min(obj.size_m[:2]) / 2
    centers, radii = object_spheres(obj, dt, pb.device)
    held = Held(object_id, radius, h, lambda P: _inv(T_obj_tcp(P)), centers, radii)
    dyn = pb.dynamic_obstacles()
    target = Dynamic(obj, T0)
    pb.segments.append(SegmentSpec("MoveFree", start, k_pre, None, False, 1, [*dyn, target]))
    pb.segments.append(SegmentSpec(op, k_pre, k_grasp, None, False, 0, dyn, object_id, reach=[target]))
    pb.moved.add(object_id)
    pb.segments.append(SegmentSpec(op, k_grasp, k_lift, held, True, 0, pb.dynamic_obstacles(object_id), object_id))
    pb.held = held
    pb.end_block(blk)


def _inv(T: Tensor) -> Tensor:
    R = T[..., :3, :3].transpose(-1, -2)
    return make_T(R, -(R @ T[..., :3, 3:4])[..., 0])


def _held_or_raise(pb: Problem, op: str) -> Held:
    if pb.held is None:
        raise ValueError(f"{op} needs a held object; the skeleton has no Pick before it")
    return pb.held


def add_pour(pb: Problem, target_id: str) -> None:
    """MoveHolding to above the target with the lip over its opening, then Pour (tilt)."""
    blk = pb.begin_block("pour")
    held = _held_or_raise(pb, "Pour")
    A = object_by_id(pb.world, held.object_id)
    Bt = pose_to_T(object_by_id(pb.world, target_id).pose, torch.float64)
    Bobj = object_by_id(pb.world, target_id)
    b_top = float(Bt[2, 3]) + Bobj.height_m / 2
    key = f"{held.object_id}>{target_id}:"
    pb.uniform(key + "beta", 0.0, 2 * math.pi, bounded=False)
    pb.uniform(key + "psi", 0.0, 2 * math.pi, bounded=False)
    rho = A.opening_radius_m if A.opening_radius_m > 0 else A.radius_m
    bx, by = float(Bt[0, 3]), float(Bt[1, 3])
    zc = b_top + POUR_CLEARANCE_M + A.height_m / 2
    dt = pb.dtype
    ez = torch.tensor([0.0, 0.0, 1.0], dtype=dt, device=pb.device)
    tilt = math.radians(POUR_TILT_DEG)

    def T_pre(P: Params) -> Tensor:
        b, psi = P[key + "beta"], P[key + "psi"]
        p = torch.stack([bx - rho * torch.cos(b), by - rho * torch.sin(b), torch.full_like(b, zc)], -1)
        return make_T(rot_z(psi), p)

    def T_pour(P: Params) -> Tensor:
        b = P[key + "beta"]
        d = torch.stack([torch.cos(b), torch.sin(b), torch.zeros_like(b)], -1)
        axis = torch.cross(ez.expand_as(d), d, dim=-1)
        lip = torch.stack([torch.full_like(b, bx), torch.full_like(b, by), torch.full_like(b, zc + A.height_m / 2)], -1)
        Rt = axis_angle(axis, torch.full_like(b, tilt))
        return trans(lip) @ make_T(Rt, torch.zeros_like(lip)) @ trans(-lip) @ T_pre(P)

    T_tcp_obj = held.T_tcp_obj
    start = pb.last()
    k_pre = pb.add_keyframe(key + "prepour", lambda P: T_pre(P) @ _inv(T_tcp_obj(P)))
    k_pour = pb.add_keyframe(key + "pour", lambda P: T_pour(P) @ _inv(T_tcp_obj(P)))
    dyn = pb.dynamic_obstacles(held.object_id)
    lip = (bx, by, zc + A.height_m / 2)
    pb.segments.append(SegmentSpec("MoveHolding", start, k_pre, held, True, 1, dyn, held.object_id))
    pb.segments.append(SegmentSpec("Pour", k_pre, k_pour, held, False, 0, dyn, target_id, pivot=lip,
                                   tilt_deg=POUR_TILT_DEG))
    # back to upright along the same arc, ending at the pre-pour configuration itself
    pb.segments.append(SegmentSpec("Pour", k_pour, k_pre, held, False, 0, dyn, target_id, pivot=lip))
    pb.cursor = k_pre
    pb.end_block(blk)


def add_place(
    pb: Problem,
    center: tuple[float, float],
    half: tuple[float, float],
    top_z: float,
    label: str,
    support: tuple[tuple[float, float], tuple[float, float]],
) -> None:
    """MoveHolding to above the target, lower it upright onto the support face ``support``
    (centre, half extents) inside the rectangle ``center +- half`` (already shrunk by the
    footprint), release and retreat (Place)."""
    blk = pb.begin_block("place")
    held = _held_or_raise(pb, "Place")
    key = f"{held.object_id}@{label}:"
    pb.uniform(key + "x", center[0] - half[0], center[0] + half[0], bounded=False)
    pb.uniform(key + "y", center[1] - half[1], center[1] + half[1], bounded=False)
    # the tag (the object's +x) faces both cameras, as the lab sets objects out: the next World
    # State must see what this plan put down
    facing = load_layout().yaw_facing_cameras(*center)
    pb.uniform(key + "psi", facing - TAG_YAW_SLACK_RAD, facing + TAG_YAW_SLACK_RAD)
    zc = top_z + held.height_m / 2
    dt = pb.dtype

    def T_place(P: Params) -> Tensor:
        x, y, psi = P[key + "x"], P[key + "y"], P[key + "psi"]
        return make_T(rot_z(psi), torch.stack([x, y, torch.full_like(x, zc)], -1))

    up = trans(torch.tensor([0.0, 0.0, LIFT_M], dtype=dt, device=pb.device))
    back = trans(torch.tensor([0.0, 0.0, -APPROACH_M], dtype=dt, device=pb.device))
    T_tcp_obj = held.T_tcp_obj
    start = pb.last()
    k_pre = pb.add_keyframe(key + "preplace", lambda P: up @ T_place(P) @ _inv(T_tcp_obj(P)))
    k_place = pb.add_keyframe(key + "place", lambda P: T_place(P) @ _inv(T_tcp_obj(P)))
    k_ret = pb.add_keyframe(key + "retreat", lambda P: T_place(P) @ _inv(T_tcp_obj(P)) @ back)
    dyn = pb.dynamic_obstacles(held.object_id)
    pb.segments.append(SegmentSpec("MoveHolding", start, k_pre, held, True, 1, dyn, held.object_id))
    pb.segments.append(SegmentSpec("Place", k_pre, k_place, held, True, 0, dyn, held.object_id))
    pb.poses[held.object_id] = T_place
    pb.regions.append(RegionTerm(key + "region", lambda P: _vec(P, P[key + "x"], P[key + "y"]), center, half))
    pb.supports.append(SupportTerm(k_place, support[0], support[1], top_z, held.radius_m, held))
    placed = Dynamic(object_by_id(pb.world, held.object_id), T_place)
    pb.segments.append(
        SegmentSpec("Place", k_place, k_ret, None, False, 0, dyn, held.object_id, reach=[placed])
    )
    pb.held = None
    pb.end_block(blk)


def add_drop(pb: Problem, vessel_id: str) -> None:
    """MoveHolding the (small) held object above a vessel's opening, release it, retreat (Place)."""
    blk = pb.begin_block("drop")
    held = _held_or_raise(pb, "Drop")
    V = object_by_id(pb.world, vessel_id)
    key = f"{held.object_id}@{vessel_id}:"
    slack = max(V.opening_radius_m - held.radius_m, 0.0)
    half = (slack / math.sqrt(2), slack / math.sqrt(2))
    pb.uniform(key + "dx", -half[0], half[0], bounded=False)
    pb.uniform(key + "dy", -half[1], half[1], bounded=False)
    pb.uniform(key + "psi", 0.0, 2 * math.pi, bounded=False)
    T_V = pb.pose_of(vessel_id)
    dz = V.height_m / 2 + DROP_CLEARANCE_M + held.height_m / 2
    dt = pb.dtype

    def T_drop(P: Params) -> Tensor:
        dx, dy, psi = P[key + "dx"], P[key + "dy"], P[key + "psi"]
        off = make_T(rot_z(psi), torch.stack([dx, dy, torch.full_like(dx, dz)], -1))
        Tv = T_V(P)
        # keep the vessel's axis, drop its yaw: the offset is in a yaw-free frame at the opening
        Tv_pos = make_T(torch.eye(3, dtype=dt, device=Tv.device).expand(Tv.shape[0], 3, 3), Tv[..., :3, 3])
        return Tv_pos @ off

    back = trans(torch.tensor([0.0, 0.0, -APPROACH_M], dtype=dt, device=pb.device))
    T_tcp_obj = held.T_tcp_obj
    start = pb.last()
    k_pre = pb.add_keyframe(key + "predrop", lambda P: T_drop(P) @ _inv(T_tcp_obj(P)))
    k_ret = pb.add_keyframe(key + "retreat", lambda P: T_drop(P) @ _inv(T_tcp_obj(P)) @ back)
    dyn = pb.dynamic_obstacles(held.object_id)
    pb.segments.append(SegmentSpec("MoveHolding", start, k_pre, held, False, 1, dyn, held.object_id))
    pb.regions.append(RegionTerm(key + "opening", lambda P: _vec(P, P[key + "dx"], P[key + "dy"]), (0.0, 0.0), half))
    pb.segments.append(SegmentSpec("Place", k_pre, k_ret, None, False, 0, dyn, vessel_id))
    pb.moved.add(held.object_id)
    pb.poses[held.object_id] = lambda P: T_drop(P)
    pb.held = None
    pb.end_block(blk)


# ---- target rectangles


SHOULDER_SWEEP_M = 0.27
"""How far from the base axis the shoulder's j2 housing reaches, at 8-22 cm above the table, whatever
the other joints do (services/planner/README.md): an object standing inside that circle blocks every
j1 rotation across it, and the arm on the far side of it can reach nothing beyond."""
SWEEP_CLEARANCE_M = 0.015  # the robot spheres' 5 mm inflation plus a non-target object's 10 mm margin


def cell_rect(cell: str, footprint_r: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Where in a grid cell an object of footprint radius ``footprint_r`` (m) may be set down: the
    cell's centre and half extents shrunk by the footprint, and, in a near-row cell, with the edge
    toward the base moved out so that the object stands clear of the circle the shoulder sweeps
    (seen: a flask put down 3 cm inside G2 left no Stir and no park a way past it)."""
    g = load_layout().grid
    cx, cy = g.centre(cell)
    hx, hy = max(g.cell_size_m[0] / 2 - footprint_r, 1e-3), max(g.cell_size_m[1] / 2 - footprint_r, 1e-3)
    x0, x1, y0, y1 = cx - hx, cx + hx, cy - hy, cy + hy
    r_min = SHOULDER_SWEEP_M + SWEEP_CLEARANCE_M + footprint_r
    y_near = 0.0 if y0 <= 0.0 <= y1 else min(abs(y0), abs(y1))
    if cx > 0 and y_near < r_min:
        x0 = min(max(x0, math.sqrt(r_min**2 - y_near**2)), x1 - 2e-3)
    return ((x0 + x1) / 2, cy), ((x1 - x0) / 2, hy)


def _table_face() -> tuple[tuple[float, float], tuple[float, float]]:

    t = load_layout().table
    xr, yr = t["x_range_m"], t["y_range_m"]
    assert isinstance(xr, list) and isinstance(yr, list)
    return ((xr[0] + xr[1]) / 2, (yr[0] + yr[1]) / 2), ((xr[1] - xr[0]) / 2, (yr[1] - yr[0]) / 2)


def _footprint(o: Body) -> float:
    return o.radius_m if o.primitive == "cylinder" else 0.5 * math.hypot(o.size_m[0], o.size_m[1])


def _cell_of(o: Body) -> str:

    cell = load_layout().grid.cell_at(o.pose.position_m[0], o.pose.position_m[1])
    if cell is None:
        raise ValueError(f"{o.id} stands off the grid; give the goal a return cell")
    return cell


def build_transfer(pb: Problem, goal: TransferGoal) -> None:
    A = object_by_id(pb.world, goal.from_vessel)
    add_pick(pb, A.id)
    add_pour(pb, goal.to_vessel)
    c, h = cell_rect(goal.return_cell or _cell_of(A), _footprint(A))
    add_place(pb, c, h, 0.0, "return", _table_face())


def _equipment_top(world: Scene, cell: str) -> tuple[tuple[float, float], tuple[float, float], float] | None:
    """(centre, half extents, top z) of the equipment standing in ``cell`` (the scale in G5, the
    stirrer in G8), or None for a bare cell."""

    grid = load_layout().grid
    for e in world.equipment:
        p = e.pose.position_m
        if grid.cell_at(p[0], p[1]) == cell:
            return (p[0], p[1]), (e.size_m[0] / 2, e.size_m[1] / 2), p[2] + e.size_m[2] / 2
    return None


def build_move(pb: Problem, goal: MoveGoal) -> None:
    o = object_by_id(pb.world, goal.object_id)
    add_pick(pb, o.id)
    on = _equipment_top(pb.world, goal.cell)
    if on is not None:  # onto the scale or the stirrer: rest on its top face, inside it
        c, h, top = on
        r = _footprint(o)
        add_place(pb, c, (max(h[0] - r, 1e-3), max(h[1] - r, 1e-3)), top, goal.cell, (c, h))
        return
    c, h = cell_rect(goal.cell, _footprint(o))
    add_place(pb, c, h, 0.0, goal.cell, _table_face())


def _stirrer(world: Scene) -> tuple[tuple[float, float], tuple[float, float], float]:
    for e in world.equipment:
        if e.kind == "hotplate_stirrer":
            p = e.pose.position_m
            return (p[0], p[1]), (e.size_m[0] / 2, e.size_m[1] / 2), p[2] + e.size_m[2] / 2
    raise ValueError("Stir needs a hotplate_stirrer in the World State's equipment")


def on_stirrer(world: Scene, o: Body, tol_m: float = 0.005) -> bool:
    c, h, top = _stirrer(world)
    p = o.pose.position_m
    return abs(p[0] - c[0]) <= h[0] and abs(p[1] - c[1]) <= h[1] and abs(p[2] - o.height_m / 2 - top) <= tol_m


def build_stir(pb: Problem, goal: StirGoal) -> None:
    V = object_by_id(pb.world, goal.vessel)
    if not on_stirrer(pb.world, V):
        c, h, top = _stirrer(pb.world)
        r = _footprint(V)
        add_pick(pb, V.id)
        add_place(pb, c, (max(h[0] - r, 1e-3), max(h[1] - r, 1e-3)), top, "stirrer", (c, h))
    if goal.stir_bar:
        add_pick(pb, goal.stir_bar)
        add_drop(pb, V.id)
