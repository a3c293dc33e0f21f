"""Seeded random benchmark scenes (World State + goal) for the three tasks of the paper's Table 4.

Objects stand upright in random free grid cells with a random offset inside the cell; the stirrer
(G8) and the scale (G5) are where models/lab_layout.json puts them.
"""

from __future__ import annotations

import json
import math
import random

from models import CELLS, HERE, load_labware, load_layout
from schemas.base import Pose
from schemas.planner import EquipmentState, Goal, MoveGoal, ObjectState, StirGoal, TransferGoal, WorldState

# a fixed start configuration (rad): elbow up over the base, the three-finger TCP 0.4 m above
# (0.35, 0) pointing down, free of self-collision in the sphere model
Q_HOME: tuple[float, float, float, float, float, float] = (2.846, -1.917, 1.613, -1.267, -1.571, -1.867)
TASK_TOOLS = {"transfer": "two_finger", "move": "three_finger", "stir": "three_finger"}


def stir_bar_size_m() -> tuple[float, float, float]:
    """The stir bar's bounding box (m) from models/labware.json's ``stir_bar`` (a capsule along x).

    models.Labware does not expose that entry (yet), so it is read from the file directly.
    """
    bar = json.loads((HERE / "labware.json").read_text())["stir_bar"]
    r, hl = float(bar["radius_m"]), float(bar["half_length_m"])
    return (2 * (hl + r), 2 * r, 2 * r)


def _equipment() -> tuple[EquipmentState, ...]:
    lay = load_layout()
    out = []
    for eid, e in lay.equipment.items():
        x, y = lay.grid.centre(e.cell)
        out.append(EquipmentState(id=eid, kind=e.kind, pose=Pose(position_m=(x, y, e.size_m[2] / 2)), size_m=e.size_m))
    return tuple(out)


def _object(oid: str, x: float, y: float, yaw: float, z0: float = 0.0) -> ObjectState:
    k = load_labware().kinds[oid.rsplit("_", 1)[0]]
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    if k.primitive == "cylinder":
        return ObjectState(
            id=oid,
            kind=oid.rsplit("_", 1)[0],
            pose=Pose(position_m=(x, y, z0 + k.height_m / 2), quat_wxyz=q),
            primitive="cylinder",
            radius_m=k.radius_m,
            height_m=k.height_m,
            opening_radius_m=k.opening_radius_m,
        )
    return ObjectState(
        id=oid, kind="box", pose=Pose(position_m=(x, y, z0 + k.size_m[2] / 2), quat_wxyz=q), primitive="box", size_m=k.size_m
    )


def random_scene(task: str, seed: int, n_distractors: int = 3) -> tuple[WorldState, Goal, str]:
    """(world, goal, tool) for task transfer|move|stir. Raises ValueError listing the tasks."""
    if task not in TASK_TOOLS:
        raise ValueError(f"unknown task {task!r}; tasks: {', '.join(TASK_TOOLS)}")
    rng = random.Random(f"{task}:{seed}")
    lay = load_layout()
    equip = {e.cell for e in lay.equipment.values()}
    free = [c for c in CELLS if c not in equip]
    rng.shuffle(free)
    objs: list[ObjectState] = []
    grid = {c: "" for c in CELLS}

    def put(oid: str, cell: str, z0: float = 0.0) -> None:
        cx, cy = lay.grid.centre(cell)
        j = 0.025
        o = _object(oid, cx + rng.uniform(-j, j), cy + rng.uniform(-j, j), rng.uniform(-math.pi, math.pi), z0)
        objs.append(o)
        grid[cell] = oid

    goal: Goal
    if task == "transfer":
        put("beaker_A", free.pop())
        put(rng.choice(["flask_B", "beaker_B"]), free.pop())
        goal = TransferGoal(from_vessel="beaker_A", to_vessel=objs[1].id)
    elif task == "move":
        oid = rng.choice(["bottle_A", "flask_A", "beaker_A"])
        put(oid, free.pop())
        goal = MoveGoal(object_id=oid, cell=free.pop())
    else:
        put("flask_A", free.pop())
        cell = free.pop()
        cx, cy = lay.grid.centre(cell)
        objs.append(
            ObjectState(
                id="stirbar_A",
                kind="stir_bar",
                primitive="box",
                size_m=stir_bar_size_m(),
                pose=Pose(
                    position_m=(cx + rng.uniform(-0.03, 0.03), cy + rng.uniform(-0.03, 0.03), stir_bar_size_m()[2] / 2),
                    quat_wxyz=(1.0, 0.0, 0.0, 0.0),
                ),
            )
        )
        grid[cell] = "stirbar_A"
        goal = StirGoal(vessel="flask_A", stir_bar="stirbar_A", rpm=300, duration_s=20)
    pool = [f"{k}_{s}" for k in ("beaker", "flask", "tube", "bottle") for s in "CD"]
    rng.shuffle(pool)
    for oid in pool[:n_distractors]:
        if free:
            put(oid, free.pop())
    world = WorldState(objects=tuple(objs), equipment=_equipment(), mounted_tool=TASK_TOOLS[task], grid=grid)
    return world, goal, TASK_TOOLS[task]
