"""Seeded random benchmark scenes (World State + goal) for the three tasks of the paper's Table 4.

Each scene is a ``schemas.perception.WorldState`` as perception would publish it: objects stand
upright in random free grid cells with a random offset inside the cell and, as the lab sets them out
(and as the sim's scenes have them), their tag within 15 degrees of facing both cameras
(``yaw="facing"``; ``yaw="uniform"`` draws any yaw, so some objects' tags face away from
every camera), targets carry no collision
margin and every other object perception's default 10 mm; the stirrer (G8) and the scale (G5) are
where models/lab_layout.json puts them. The stir bar is not listed (it has no tag): the planner
takes it from its registered home.
"""

from __future__ import annotations

import math
import random

from models import CELLS, SET_OUT_YAW_JITTER_RAD, load_labware, load_layout
from schemas.base import Pose
from schemas.perception import EquipmentState, ObjectState, Primitive, WorldState
from schemas.planner import STIR_BAR_ID, Goal, MoveGoal, StirGoal, TransferGoal

# a fixed start configuration (rad): elbow up over the base, the three-finger TCP 0.4 m above
# (0.35, 0) pointing down, free of self-collision in the sphere model
Q_HOME: tuple[float, float, float, float, float, float] = (2.846, -1.917, 1.613, -1.267, -1.571, -1.867)
# the start configurations a benchmark may begin from: "park" is where the system's executive
# leaves the arm before every plan (models/lab_layout.json); "home" is Q_HOME, on the other
# shoulder branch, from which the j2 housing must sweep the near row on its way to the left half
# of the grid (an object there can make a scene infeasible from "home", and only from there)
START_CONFIGS: dict[str, tuple[float, float, float, float, float, float]] = {
    "park": load_layout().park_q_rad,
    "home": Q_HOME,
}
TASK_TOOLS = {"transfer": "two_finger", "move": "three_finger", "stir": "three_finger"}
NON_TARGET_INFLATE_M = 0.01  # services/perception/world_state.py WorldStateConfig.inflate_m


def equipment() -> tuple[EquipmentState, ...]:
    """The fixed equipment of models/lab_layout.json, standing on the table in its cell."""
    lay = load_layout()
    out = []
    for eid, e in lay.equipment.items():
        x, y = lay.grid.centre(e.cell)
        out.append(
            EquipmentState(
                id=eid,
                kind=e.kind,
                cell=e.cell,
                pose=Pose(position_m=(x, y, e.size_m[2] / 2)),
                primitive=Primitive(kind="box", size_m=e.size_m),
            )
        )
    return tuple(out)


def labware_object(oid: str, x: float, y: float, yaw: float, target: bool, z0: float = 0.0) -> ObjectState:
    """``oid`` (a registry id such as ``beaker_A``) standing upright on a surface at height z0 (m)."""
    kind = oid.rsplit("_", 1)[0]
    k = load_labware().kinds[kind]
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    prim = (
        Primitive(kind="cylinder", radius_m=k.radius_m, height_m=k.height_m)
        if k.primitive == "cylinder"
        else Primitive(kind="box", size_m=k.size_m)
    )
    return ObjectState(
        id=oid,
        kind=kind,
        pose=Pose(position_m=(x, y, z0 + k.full_height_m / 2), quat_wxyz=q),
        primitive=prim,
        inflate_m=0.0 if target else NON_TARGET_INFLATE_M,
        is_target=target,
        cell=load_layout().grid.cell_at(x, y),
        source="fused",
        cameras=("cam1", "cam2"),
        seen_ns=0,
    )


def world_state(objects: tuple[ObjectState, ...], mounted_tool: str | None) -> WorldState:
    """A World State of these objects, the layout's equipment and the grid occupancy."""
    grid: dict[str, str | None] = {c: None for c in CELLS}
    for o in objects:
        if o.cell is not None:
            grid[o.cell] = o.id
    return WorldState(objects=objects, equipment=equipment(), mounted_tool=mounted_tool, grid=grid)


YAWS = ("facing", "uniform")


def random_scene(task: str, seed: int, n_distractors: int = 3, yaw: str = "facing") -> tuple[WorldState, Goal, str]:
    """(world, goal, tool) for task transfer|move|stir. Raises ValueError listing the tasks or the
    yaw distributions. The two yaw distributions draw the same positions for a seed."""
    if task not in TASK_TOOLS:
        raise ValueError(f"unknown task {task!r}; tasks: {', '.join(TASK_TOOLS)}")
    if yaw not in YAWS:
        raise ValueError(f"unknown yaw distribution {yaw!r}; yaw: {', '.join(YAWS)}")
    rng = random.Random(f"{task}:{seed}")
    lay = load_layout()
    equip = {e.cell for e in lay.equipment.values()}
    free = [c for c in CELLS if c not in equip]
    rng.shuffle(free)
    objs: list[ObjectState] = []

    def put(oid: str, cell: str, target: bool) -> None:
        cx, cy = lay.grid.centre(cell)
        j = 0.025
        x, y, u = cx + rng.uniform(-j, j), cy + rng.uniform(-j, j), rng.uniform(-1.0, 1.0)
        psi = u * math.pi if yaw == "uniform" else lay.yaw_facing_cameras(x, y) + u * SET_OUT_YAW_JITTER_RAD
        objs.append(labware_object(oid, x, y, psi, target))

    goal: Goal
    if task == "transfer":
        put("beaker_A", free.pop(), True)
        put(rng.choice(["flask_B", "beaker_B"]), free.pop(), True)
        goal = TransferGoal(from_vessel="beaker_A", to_vessel=objs[1].id)
    elif task == "move":
        oid = rng.choice(["bottle_A", "flask_A", "beaker_A"])
        put(oid, free.pop(), True)
        goal = MoveGoal(object_id=oid, cell=free.pop())
    else:
        put("flask_A", free.pop(), True)
        goal = StirGoal(vessel="flask_A", stir_bar=STIR_BAR_ID, rpm=300, duration_s=20)
    pool = [f"{k}_{s}" for k in ("beaker", "flask", "tube", "bottle") for s in "CD"]
    rng.shuffle(pool)
    for oid in pool[:n_distractors]:
        if free:
            put(oid, free.pop(), False)
    return world_state(tuple(objs), TASK_TOOLS[task]), goal, TASK_TOOLS[task]


def walled_cell(seed: int, cell: str, mounted_tool: str = "three_finger") -> tuple[WorldState, str]:
    """An impossible Move: the ``seed`` Move scene with a 0.3 m box filling ``cell`` (and nothing
    else in it), and the id of an object to move there. For the planner's failure diagnostics."""
    from models import load_layout
    from schemas.base import Pose
    from schemas.perception import Primitive

    world, _, _ = random_scene("move", seed)
    x, y = load_layout().grid.centre(cell)
    wall = ObjectState(id="box_D", kind="box", primitive=Primitive(kind="box", size_m=(0.15, 0.18, 0.3)),
                       pose=Pose(position_m=(x, y, 0.15)), inflate_m=0.0, is_target=False, cell=cell,
                       source="fused", cameras=("cam1",), seen_ns=0)
    objs = tuple(o for o in world.objects if o.cell != cell)
    return world_state((*objs, wall), mounted_tool), objs[0].id
