"""Seeded scenes for the workflow benchmarks (bench/rearrangement.py, bench/end_to_end.py).

Objects are built with the planner's scene helpers (``services.planner.scenes.labware_object``): upright,
at a random offset inside their cell, their tag within 15 degrees of facing both cameras (as the lab and
the sim set objects out), perception's 10 mm margin on non-targets; the receiving vessel of
a Transfer stands on the scale (the pour is weighed there). Congestion is placed with the Action
Reasoner's own blocking criterion: ``blocking_cells`` probes each free cell with an obstacle at its
centre and keeps the cells the reasoner would clear for a step, so "an obstacle where the step needs
room" means what the reasoner means by it. Start configurations are a known free configuration (the
planner's home, or the layout's park) plus uniform joint noise, checked free of self- and world
collision.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

import numpy as np
import torch

from models import CELLS, SET_OUT_YAW_JITTER_RAD, load_labware, load_layout
from schemas.llm import InventoryItem, PlacedObject, ReasonRequest, Step
from schemas.perception import ObjectState, WorldState
from schemas.planner import ParkGoal
from services.executive.ports import Joints
from services.executive.steps import layout_of
from services.llm.reasoner import Reasoner, ReasonError
from services.planner.geometry import INFLATE_M
from services.planner.robot import RobotModel
from services.planner.scenes import START_CONFIGS, labware_object, world_state
from services.planner.verify import Waypoint, first_collision, penetration_m
from services.planner.world import scene_from_request

JITTER_M = 0.02  # offset of an object from its cell centre, each axis
ON_EQUIPMENT_JITTER_M = 0.008  # on the scale/stirrer top: small enough to stay on it
OBSTACLE_POOL = ("beaker_C", "beaker_D", "flask_C", "flask_D", "tube_C", "bottle_C", "bottle_D", "box_A", "box_B")
PUT_DRAWS = 50
OVERLAP_TOL_M = 1e-3
START_NOISE_RAD = 0.15
TOOLS = ("two_finger", "three_finger", "suction")


def free_cells(objects: Sequence[ObjectState]) -> list[str]:
    """Grid cells holding no object and no fixed equipment, in grid order."""
    equip = {e.cell for e in load_layout().equipment.values()}
    taken = {o.cell for o in objects}
    return [c for c in CELLS if c not in equip and c not in taken]


def put(rng: random.Random, oid: str, cell: str, target: bool = False, among: Sequence[ObjectState] = ()) -> ObjectState:
    """``oid`` upright in ``cell`` at a random offset, its tag toward the cameras; on the equipment's top face when the
    cell holds the scale or the stirrer. An offset at which its shape would reach into the equipment or into one of
    ``among`` (the objects already set out) is drawn again: no lab holds such a scene. Raises ValueError naming
    the cell when PUT_DRAWS offsets all overlap."""
    lay = load_layout()
    cx, cy = lay.grid.centre(cell)
    on = [e for e in lay.equipment.values() if e.cell == cell]
    j = ON_EQUIPMENT_JITTER_M if on else JITTER_M
    z0 = on[0].size_m[2] if on else 0.0
    for _ in range(PUT_DRAWS):
        x, y = cx + rng.uniform(-j, j), cy + rng.uniform(-j, j)
        yaw = lay.yaw_facing_cameras(x, y) + rng.uniform(-1.0, 1.0) * SET_OUT_YAW_JITTER_RAD
        o = labware_object(oid, x, y, yaw, target, z0=z0)
        if not overlapping(o, among):
            return o
    raise ValueError(f"{oid} fits nowhere in {cell} in {PUT_DRAWS} draws without reaching into a neighbour")


def overlapping(o: ObjectState, among: Sequence[ObjectState]) -> list[str]:
    """The equipment and the objects of ``among`` that ``o``'s exact shape reaches into by more than
    OVERLAP_TOL_M (standing on the scale's or the stirrer's top is touching, not overlapping)."""
    scene = scene_from_request(world_state((*among, o), None), ParkGoal(), TOOLS[0])
    others = {b.id for b in among}
    body = next(b for b in scene.objects if b.id == o.id)
    return [b.id for b in (*scene.equipment, *(b for b in scene.objects if b.id in others))
            if penetration_m(body, b) > OVERLAP_TOL_M]


def blocking_cells(step: Step, layout: Sequence[PlacedObject], probe: str, cells: Sequence[str]) -> list[str]:
    """Those of ``cells`` where the obstacle ``probe`` (an id of the labware registry), standing at the
    cell's centre among ``layout`` (which must not list it), would be moved away by the Action Reasoner
    before ``step`` (reasoned without a next step)."""
    reasoner = Reasoner()
    kind = load_labware().kind_of(probe)
    out = []
    for c in cells:
        try:
            reply = reasoner.reason(ReasonRequest(current=step, objects=(*layout, PlacedObject(id=probe, kind=kind,
                                                                                              cell=c))))
        except ReasonError:
            continue
        if any(r.object_id == probe for r in reply.rearrangements):
            out.append(c)
    return out


def congest(rng: random.Random, objects: list[ObjectState], steps: Sequence[Step], n_obstacles: int,
            min_free: int) -> list[ObjectState]:
    """``objects`` plus up to ``n_obstacles`` obstacles from OBSTACLE_POOL: for each step of ``steps``
    in turn, one in a free cell that step needs clear (``blocking_cells``), when there is one; then in
    random free cells; always leaving ``min_free`` cells free for rearrangement targets."""
    pool = [p for p in OBSTACLE_POOL if p not in {o.id for o in objects}]
    rng.shuffle(pool)
    added = 0
    for step in steps:
        if not pool or added >= n_obstacles or len(free_cells(objects)) <= min_free:
            break
        layout = layout_of(world_state(tuple(objects), None))
        cells = blocking_cells(step, layout, pool[-1], free_cells(objects))
        if cells:
            objects.append(put(rng, pool.pop(), rng.choice(cells), among=objects))
            added += 1
    while pool and added < n_obstacles and len(free_cells(objects)) > min_free:
        objects.append(put(rng, pool.pop(), rng.choice(free_cells(objects)), among=objects))
        added += 1
    return objects


START_BASES: dict[str, tuple[str, ...]] = {"park": ("park",), "mixed": ("home", "park")}
"""``--start`` of the workflow benchmarks -> the START_CONFIGS a trial's start is drawn around.
park: where the sim's reset leaves the arm (``services/sim/placement.py``) and the executive after
every plan; mixed: Q_HOME or park, each with even odds."""


def robot_start(rng: random.Random, world: WorldState, tool: str, tries: int = 50, start: str = "park") -> Joints:
    """A random arm configuration free of self- and world collision with ``tool`` mounted: one of
    ``START_BASES[start]`` (the planner's home or the layout's park), each joint moved by up to
    START_NOISE_RAD. Raises RuntimeError when ``tries`` draws all collide, KeyError for an unknown
    ``start``."""
    robot = RobotModel(tool, dtype=torch.float64)
    scene = scene_from_request(world, ParkGoal(), tool)
    radii = (robot.spheres.radius - INFLATE_M).clamp_min(1e-3)
    allowed = START_BASES[start]
    for _ in range(tries):
        # drawn from both in every mode: a seed's draws (and so mostly its scene and sentence) stay
        # those of the runs before ``start`` existed
        name = rng.choice(START_BASES["mixed"])
        base = START_CONFIGS[name if name in allowed else allowed[0]]
        q = tuple(b + rng.uniform(-START_NOISE_RAD, START_NOISE_RAD) for b in base)
        c = robot.centers(robot.frames(torch.tensor(q, dtype=torch.float64)))
        i, j = robot.pairs[:, 0], robot.pairs[:, 1]
        if bool(((c[i] - c[j]).norm(dim=-1) < radii[i] + radii[j]).any()):
            continue
        if first_collision(robot, scene, [Waypoint(np.array(q), None, {})]) is None:
            return q  # type: ignore[return-value]
    raise RuntimeError(f"no collision-free start configuration for {tool} in {tries} draws")


def inventory_of(world: WorldState, contents: dict[str, tuple[float, str]]) -> tuple[InventoryItem, ...]:
    """The lab notebook's start: every object of ``world``, holding ``contents[id]`` = (mL, reagent)
    or empty."""
    out = []
    for o in world.objects:
        ml, reagent = contents.get(o.id, (0.0, ""))
        out.append(InventoryItem(id=o.id, kind=o.kind, volume_ml=ml, reagent=reagent or None))
    return tuple(out)
