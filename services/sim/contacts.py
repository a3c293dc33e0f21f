"""Unexpected-contact watch: which arm or tool geoms touch something they should not.

The arm links and tool housings collide with nothing in the physics (``services/sim/scene.py``:
the planner keeps them clear), so an arm that sweeps through a beaker would pass through it
unnoticed. This watch measures it instead: every device tick of a running trajectory it takes
the signed distance (``mujoco.mj_geomDistance``) between each *robot geom* (arm links j1..j6 and
every geom of the mounted tool, finger pads included) and each *world geom* (table, scale,
stirrer, labware, stir bar, the parked tools), and reports the pairs that penetrate. A
bounding-sphere test (``geom_rbound``) skips pairs that cannot touch, so a check costs a dozen or
so distance calls (25-40 µs here, 2-3 % of the physics).

Not counted: the held object (the fingers or cup hold it), objects the trajectory names in
``allowed_contacts`` (the approach target, a tool being docked), the stir bar inside the held
vessel, and link 1 against the table (its capsule reaches into the table top where the base is
bolted down, the same at every j1).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from models import TOOL_NAMES, ToolName

ARM_LINKS = ("fr5_link1", "fr5_link2", "fr5_link3", "fr5_link4", "fr5_link5", "fr5_link6")
FIXED_GEOMS = {"table": "table", "scale_housing": "scale", "scale_plate_geom": "scale", "stirrer_housing": "stirrer"}
EXCLUDED_PAIRS = {("fr5_link1", "table")}
"""(robot body, world label) pairs that touch by construction."""


@dataclass(frozen=True)
class Touch:
    """One penetrating pair at one instant: robot geom id, what it touched, depth (m, > 0)."""

    robot_geom: int
    other: str
    depth_m: float


def _subtree(m: mujoco.MjModel, root: int) -> set[int]:
    out = set()
    for b in range(m.nbody):
        a = b
        while a != 0 and a != root:
            a = m.body_parentid[a]
        if a == root:
            out.add(b)
    return out


class ContactWatch:
    """Built once per model; ``check`` is called with the current data."""

    def __init__(self, m: mujoco.MjModel, objects: tuple[str, ...]) -> None:
        self.m = m
        arm_bodies = {m.body(b).id for b in ARM_LINKS}
        self.arm = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in arm_bodies], dtype=int)
        self.tool_bodies = {t: _subtree(m, m.body(f"tool_{t}").id) for t in TOOL_NAMES}
        self.tool_geoms = {
            t: np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in bs], dtype=int)
            for t, bs in self.tool_bodies.items()
        }
        world: dict[int, str] = {m.geom(n).id: label for n, label in FIXED_GEOMS.items()}
        for o in objects:
            world[m.geom(f"{o}_geom").id] = o
        world[m.geom("stir_bar_geom").id] = "stir_bar"
        self._world = world
        self.body_name = {g: m.body(int(m.geom_bodyid[g])).name for g in range(m.ngeom)}
        # Per mounted tool (None: bare flange): robot geoms, world geoms and their labels, and the
        # (robot, world) pairs excluded by construction, all precomputed so a check is array work.
        self._sets: dict[ToolName | None, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._columns: dict[ToolName | None, dict[str, np.ndarray]] = {}
        for mounted in (None, *TOOL_NAMES):
            robot = self.arm if mounted is None else np.concatenate([self.arm, self.tool_geoms[mounted]])
            pairs = list(world.items()) + [
                (int(g), f"tool_{t}") for t in TOOL_NAMES if t != mounted for g in self.tool_geoms[t]
            ]
            wg = np.array([g for g, _ in pairs], dtype=int)
            labels = np.array([lab for _, lab in pairs])
            skip = np.array([[(self.body_name[int(r)], lab) in EXCLUDED_PAIRS for lab in labels] for r in robot])
            reach = (m.geom_rbound[robot][:, None] + m.geom_rbound[wg][None, :]) ** 2
            self._sets[mounted] = (robot, wg, labels, np.where(skip, -1.0, reach))
            self._columns[mounted] = {lab: np.flatnonzero(labels == lab) for lab in set(labels.tolist())}
        self._fromto = np.zeros(6)

    def labels(self) -> set[str]:
        """Every name ``other`` can take (what ``allowed_contacts`` may list)."""
        return {*self._world.values(), *(f"tool_{t}" for t in TOOL_NAMES)}

    def check(self, d: mujoco.MjData, mounted: ToolName | None, ignore: set[str]) -> list[Touch]:
        """Penetrating (robot geom, world thing) pairs now, skipping anything labelled in ``ignore``."""
        m = self.m
        robot, wg, labels, reach = self._sets[mounted]
        diff = d.geom_xpos[robot][:, None, :] - d.geom_xpos[wg][None, :, :]
        near = np.einsum("ijk,ijk->ij", diff, diff) < reach  # bounding spheres overlap (-1: never)
        cols = self._columns[mounted]
        for lab in ignore:
            if lab in cols:
                near[:, cols[lab]] = False
        out = []
        for i, j in np.argwhere(near):
            rg = int(robot[i])
            dist = mujoco.mj_geomDistance(m, d, rg, int(wg[j]), 0.001, self._fromto)
            if dist < 0:
                out.append(Touch(rg, str(labels[j]), -float(dist)))
        return out
