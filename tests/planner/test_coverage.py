"""The planner's sphere model covers every robot geom the sim's contact watch measures.

The sim (services/sim/contacts.py) reports any penetration of an arm link or a mounted tool geom
into the world, so a part the planner leaves out of its spheres can touch things the plan thinks
are clear (the first end-to-end run did exactly that with the fingers). Here surface points of
each geom of ``models/fr5.xml`` with each tool of ``services/sim/tools.py`` mounted (fingers open)
are sampled in random configurations and must lie inside the planner's inflated spheres.
Left out by construction: the fixed base and the part of link 1 below 0.07 m, which stand where
the arm is bolted to the table (the watch excludes link 1 against the table; nothing else fits there).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from models import ARM_JOINTS, ARM_MJCF, TOOL_NAMES, load_tools
from schemas.planner import MoveGoal
from services.planner.geometry import G_GRIP
from services.planner.problem import object_spheres
from services.planner.robot import RobotModel
from services.planner.scenes import labware_object, world_state
from services.planner.world import object_by_id, scene_from_request
from services.sim.tools import TOOL_BUILDERS

TOL_M = 1e-3
SKIP_GEOMS = {"fr5_base_geom"}
LINK1_FLOOR_M = 0.07


def _surface(m: mujoco.MjModel, d: mujoco.MjData, g: int, rng: np.random.Generator, n: int = 300) -> np.ndarray:
    """Points on the surface of box, cylinder and capsule geoms, in the world frame."""
    t, s = int(m.geom_type[g]), m.geom_size[g]
    if t == int(mujoco.mjtGeom.mjGEOM_BOX):
        u = rng.uniform(-1, 1, (n, 3))
        k = rng.integers(0, 3, n)
        u[np.arange(n), k] = np.sign(u[np.arange(n), k])
        loc = u * s[:3]
    else:
        assert t in (int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_CAPSULE)), t
        r, h = s[0], s[1]
        a = rng.uniform(0, 2 * np.pi, n)
        side = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-h, h, n)], 1)
        if t == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
            v = rng.normal(size=(n, 3))
            v = r * v / np.linalg.norm(v, axis=1, keepdims=True)
            v[:, 2] += np.sign(v[:, 2]) * h
            ends = v
        else:
            rr, b = r * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
            ends = np.stack([rr * np.cos(b), rr * np.sin(b), np.where(rng.uniform(size=n) < 0.5, -h, h)], 1)
        loc = np.concatenate([side, ends])
    return loc @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]


def _arm_with(tool: str) -> tuple[mujoco.MjModel, set[int]]:
    """The arm MJCF with ``tool``'s sim body fixed at the flange; returns the model and the tool's geom ids."""
    xml = ARM_MJCF.read_text()
    parts = TOOL_BUILDERS[tool]("t", load_tools().tools[tool])
    anchor = '<site name="flange"'
    assert anchor in xml
    xml = xml.replace(anchor, f'<body name="tool" pos="0 0 0.1">{parts.body_xml}</body>{anchor}', 1)
    xml = xml.replace("</mujoco>", f"<actuator>{parts.actuator_xml}</actuator></mujoco>") if parts.actuator_xml else xml
    m = mujoco.MjModel.from_xml_string(xml, {})
    tool_body = m.body("tool").id
    tool_geoms = {g for g in range(m.ngeom) if m.body_rootid[m.geom_bodyid[g]] and _under(m, m.geom_bodyid[g], tool_body)}
    return m, tool_geoms


def _under(m: mujoco.MjModel, b: int, root: int) -> bool:
    while b not in (0, root):
        b = m.body_parentid[b]
    return b == root


def _uncovered(tool: str, trials: int = 12) -> dict[str, float]:
    """Per geom: the deepest sampled surface point outside every sphere (m; <= 0 means covered)."""
    m, tool_geoms = _arm_with(tool)
    d = mujoco.MjData(m)
    robot = RobotModel(tool, dtype=torch.float64)
    adr = [m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS]
    fingers = [j for j in range(m.njnt) if m.joint(j).name.startswith("t_f")]
    rng = np.random.default_rng(7)
    worst: dict[str, float] = {}
    for _ in range(trials):
        q = rng.uniform(robot.kin.lower.numpy(), robot.kin.upper.numpy())
        d.qpos[adr] = q
        for j in fingers:
            d.qpos[m.jnt_qposadr[j]] = m.jnt_range[j, 1]  # open
        mujoco.mj_kinematics(m, d)
        C = robot.centers(robot.frames(torch.tensor(q))).numpy()
        r = robot.radii.numpy()
        for g in range(m.ngeom):
            name = m.geom(g).name or f"{m.body(m.geom_bodyid[g]).name}/geom{g}"
            if name in SKIP_GEOMS:
                continue
            p = _surface(m, d, g, rng)
            if m.body(m.geom_bodyid[g]).name == "fr5_link1":
                p = p[p[:, 2] >= LINK1_FLOOR_M]
            gap = (np.linalg.norm(p[:, None] - C[None], axis=2) - r[None]).min(1).max()
            worst[name] = max(worst.get(name, -1.0), float(gap))
        assert tool_geoms, "the tool has geoms"
    return worst


@pytest.mark.parametrize("tool", TOOL_NAMES)
def test_spheres_cover_arm_and_tool(tool: str) -> None:
    worst = _uncovered(tool)
    assert len(worst) >= 10  # the 8 arm links (less the base) and the tool's coupling, body and grip
    bad = {k: round(v * 1e3, 1) for k, v in worst.items() if v > TOL_M}
    assert not bad, f"uncovered depth (mm) with {tool}: {bad}"


def test_grip_spheres_are_marked() -> None:
    """The gripping part is its own group (the planner lets only it reach around the grasp target)."""
    for tool in TOOL_NAMES:
        g = RobotModel(tool).spheres.group
        assert int((g == G_GRIP).sum()) >= 1, tool
    assert int((RobotModel("").spheres.group == G_GRIP).sum()) == 0


def _box_surface(half: torch.Tensor, n: int = 61) -> torch.Tensor:
    """A dense grid of points on the six faces of a box of half extents ``half`` (3,)."""
    g = torch.linspace(-1, 1, n, dtype=torch.float64)
    A, B = torch.meshgrid(g, g, indexing="ij")
    faces = []
    for ax in range(3):
        o1, o2 = [a for a in range(3) if a != ax]
        for s in (-1.0, 1.0):
            p = torch.zeros(A.numel(), 3, dtype=torch.float64)
            p[:, ax], p[:, o1], p[:, o2] = s * half[ax], A.flatten() * half[o1], B.flatten() * half[o2]
            faces.append(p)
    return torch.cat(faces)


def test_a_held_box_model_covers_its_edges_and_corners() -> None:
    box = object_by_id(scene_from_request(world_state((labware_object("box_A", 0.45, 0.0, 0.0, True),), "suction"),
                                          MoveGoal(object_id="box_A", cell="G1"), "suction"), "box_A")
    centres, radii = object_spheres(box, torch.float64)
    half = torch.tensor(box.size_m, dtype=torch.float64) / 2
    corners = torch.cartesian_prod(*[torch.tensor([-h, h], dtype=torch.float64) for h in half.tolist()])
    assert bool((torch.cdist(corners, centres) - radii).amin(1).abs().max() < 1e-9)  # every corner is a point
    surface = _box_surface(half)
    uncovered = (torch.cdist(surface, centres) - radii).amin(1)  # > 0: outside every sphere and point
    grid = radii > 0
    before = (torch.cdist(surface, centres[grid]) - radii[grid]).amin(1)
    assert float(before.max()) > 0.02  # the inscribed grid alone: (sqrt(3) - 1) r at the corners
    assert float(uncovered.max()) < 0.012
    # nothing sticks out of the box
    assert bool(((centres.abs() + radii[:, None]) <= half + 1e-9).all())
