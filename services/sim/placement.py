"""Scene plans: where every object stands, the arm's start configuration and the initial contents.

A plan is pure data drawn from a seed (``numpy.random.default_rng``), so the same seed always
gives the same plan. Objects stand upright; yaw turns the tag (object +x) toward the cameras (grid: their bisector;
storage: the camera across the table).
Footprints are oriented rectangles (a cylinder counts as its bounding square) kept apart by
``GAP_M``; grid objects stay inside their cell, the rest inside the storage strip.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from models import CELLS, HERE, SET_OUT_YAW_JITTER_RAD, load_labware, load_layout

GAP_M = 0.012
HOME_Q = load_layout().park_q_rad  # the park configuration (models/lab_layout.json)
"""Flange 0.5 m above the arm's front (x 0.2, y 0), pointing down: clear of the grid and the views."""
ARM_JITTER_RAD = 0.15
YAW_JITTER_RAD = SET_OUT_YAW_JITTER_RAD


@dataclass(frozen=True)
class Placement:
    """An upright object: centre (x, y) in m on a support whose top is ``support_z_m``; yaw in rad."""

    object_id: str
    x_m: float
    y_m: float
    yaw_rad: float
    cell: str | None


@dataclass(frozen=True)
class ScenePlan:
    placements: tuple[Placement, ...]
    arm_q_rad: tuple[float, ...]
    fills_ml: dict[str, float] = field(default_factory=dict)
    stir_bar_xy_m: tuple[float, float] = (0.0, 0.0)


def footprint_half(object_id: str) -> tuple[float, float]:
    """Half extents (m) of the object's footprint rectangle in its own frame."""
    lw = load_labware()
    spec = lw.kinds[lw.kind_of(object_id)]
    if spec.primitive == "cylinder":
        return spec.radius_m, spec.radius_m
    return spec.size_m[0] / 2, spec.size_m[1] / 2


def _corners(x: float, y: float, yaw: float, half: tuple[float, float], pad: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = half[0] + pad, half[1] + pad
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def rects_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quads given as (4, 2) corner arrays."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def _yaw_across(x: float, y: float) -> float:
    """Yaw that turns the tag toward the *farther* camera, the one across the table: it sees a
    storage lane side-on, where the near camera looks along the lane and objects hide each other."""
    cams = load_layout().cameras
    best = None
    for name in ("cam1", "cam2"):
        c = cams[name]
        assert isinstance(c, dict)
        cx, cy, _ = c["position_m"]
        d = math.hypot(cx - x, cy - y)
        if best is None or d > best[0]:
            best = (d, math.atan2(cy - y, cx - x))
    assert best is not None
    return best[1]


def _yaw_between_cameras(x: float, y: float) -> float:
    """Yaw that turns the tag to the bisector of the two cameras' bearings, so both see it."""
    return load_layout().yaw_facing_cameras(x, y)


DEFAULT_LAYOUT: dict[str, tuple[float, float]] = {
    # Grid, at cell centres: G4, G11, G12 are left free (G5 holds the scale, G8 the stirrer).
    "beaker_A": (0.30, 0.27),
    "tube_A": (0.30, 0.09),
    "bottle_A": (0.30, -0.09),
    "flask_B": (0.45, 0.09),
    "box_A": (0.45, -0.09),
    "beaker_B": (0.60, 0.27),
    "flask_A": (0.60, 0.09),
    # Storage, on STORAGE_SLOTS: right strip, then left strip.
    "box_B": (0.655, -0.615),
    "box_C": (0.20, -0.495),
    "bottle_B": (0.52, -0.655),
    "bottle_C": (0.405, -0.67),
    "beaker_C": (0.61, -0.47),
    "flask_C": (0.51, -0.47),
    "tube_B": (0.41, -0.47),
    "box_D": (0.27, 0.495),
    "bottle_D": (0.52, 0.655),
    "flask_D": (0.405, 0.67),
    "beaker_D": (0.61, 0.47),
    "tube_C": (0.51, 0.47),
    "tube_D": (0.41, 0.47),
}


def default_plan() -> ScenePlan:
    """The default scene: the fixed arrangement ``DEFAULT_LAYOUT`` (the README pictures and the tag test use it).

    The stocks (beakers A and B, tubes A and B, every bottle) are half full of water; the receivers
    (beakers C and D, every flask, tubes C and D) start empty, as a chemist would set the bench up.
    The arm is at ``HOME_Q``.
    """
    grid, lw = load_layout().grid, load_labware()
    placements = []
    for obj, (x, y) in DEFAULT_LAYOUT.items():
        cell = grid.cell_at(x, y)
        yaw = 0.0 if cell is not None else _yaw_across(x, y)
        placements.append(Placement(obj, x, y, yaw, cell))
    fills = {o: 0.5 * lw.kinds[lw.kind_of(o)].capacity_ml if o in DEFAULT_STOCKS else 0.0
             for o in lw.instances if lw.kinds[lw.kind_of(o)].capacity_ml > 0}
    return ScenePlan(tuple(placements), HOME_Q, fills, _stir_bar_home())


DEFAULT_STOCKS = frozenset({"beaker_A", "beaker_B", "tube_A", "tube_B", "bottle_A", "bottle_B", "bottle_C",
                            "bottle_D"})


@dataclass(frozen=True)
class StirBar:
    radius_m: float
    half_length_m: float
    mass_kg: float
    home_m: tuple[float, float]


def load_stir_bar() -> StirBar:
    """The stir bar from ``models/labware.json`` (key ``stir_bar``; the typed loader ignores it)."""
    raw = json.loads((HERE / "labware.json").read_text())["stir_bar"]
    hx, hy = raw["home_m"]
    return StirBar(float(raw["radius_m"]), float(raw["half_length_m"]), float(raw["mass_kg"]), (float(hx), float(hy)))


def _stir_bar_home() -> tuple[float, float]:
    return load_stir_bar().home_m


SlotKind = str
STORAGE_SLOTS_RIGHT: tuple[tuple[float, float, SlotKind], ...] = (
    # (x, y, kind). "box": a box or a vessel up to 0.10 m tall; "back": any cylinder (the far lane, where tall ones may
    # stand); "front": cylinders up to 0.12 m tall (a taller one would hide the back lane from
    # the camera across the table). These are the default scene's storage spots.
    # Every slot is within the FR5's reach for a top-down grasp (<= 0.9 m from the base). The
    # second box slot sits at the front lane's far end, where nothing stands between it and cam1.
    (0.655, -0.615, "box"),
    (0.20, -0.495, "box"),
    (0.52, -0.655, "back"),
    (0.405, -0.67, "back"),
    (0.29, -0.655, "back"),
    (0.175, -0.655, "back"),
    (0.61, -0.47, "front"),
    (0.51, -0.47, "front"),
    (0.41, -0.47, "front"),
)
RACK_CLEAR_X_M = 0.27
"""On the left strip a box stands no nearer the arm than this (x, m): at the right strip's 0.20 its
0.12 m footprint would reach under the suction tool hanging in the rack at x 0.14."""
STORAGE_SLOTS: tuple[tuple[float, float, SlotKind], ...] = STORAGE_SLOTS_RIGHT + tuple(
    # The left strip mirrors the right one about y = 0 (cam1 mirrors cam2, roughly), boxes kept clear of the rack.
    (max(x, RACK_CLEAR_X_M) if k == "box" else x, -y, k)
    for x, y, k in STORAGE_SLOTS_RIGHT
)
SLOT_JITTER_M = 0.008
SLOT_YAW_JITTER_RAD = math.radians(10)


def _in_strip(quad: np.ndarray) -> bool:
    """Whether a footprint (4, 2) lies inside the storage strip on its side of the table."""
    st = load_layout().storage
    strip = st if float(quad[:, 1].mean()) < 0 else st["left"]
    assert isinstance(strip, dict)
    (x0, x1), (y0, y1) = strip["x_range_m"], strip["y_range_m"]
    return bool(quad[:, 0].min() >= x0 and quad[:, 0].max() <= x1 and quad[:, 1].min() >= y0 and quad[:, 1].max() <= y1)


def _fits(obj: str, kind: SlotKind) -> bool:
    lw = load_labware()
    spec = lw.kinds[lw.kind_of(obj)]
    if kind == "box":
        # Boxes and short vessels only: a top grasp of anything taller is out of reach out there.
        return spec.primitive == "box" or spec.height_m <= 0.10
    if spec.primitive != "cylinder":
        return False
    return kind == "back" or spec.height_m <= 0.12


def random_plan(rng: np.random.Generator, cells_range: tuple[int, int] = (4, 7), attempts: int = 200) -> ScenePlan:
    """A random plan: 4-7 objects in distinct free grid cells, the rest on storage slots.

    Grid objects get a random offset inside their cell and yaw within ±15° of facing both
    cameras; storage objects take random compatible slots (``STORAGE_SLOTS``) with ±8 mm and
    ±10° of jitter, their tags turned toward the nearer camera. The arm starts at ``HOME_Q`` ±
    0.15 rad per joint; vessels are 20-60 % full. A draw that does not fit is redrawn from the
    same generator, so the plan is a function of the generator's state. Raises RuntimeError after
    ``attempts`` draws.
    """
    for _ in range(attempts):
        plan = _random_plan_once(rng, int(rng.integers(cells_range[0], cells_range[1] + 1)))
        if plan is not None:
            return plan
    raise RuntimeError(f"no arrangement found in {attempts} draws")


def _random_plan_once(rng: np.random.Generator, n_in_cells: int) -> ScenePlan | None:
    layout, lw = load_layout(), load_labware()
    grid = layout.grid
    free = [c for c in CELLS if c not in {e.cell for e in layout.equipment.values()}]
    objects = list(lw.instances)
    order = [objects[i] for i in rng.permutation(len(objects))]
    cells = [free[i] for i in rng.permutation(len(free))[:n_in_cells]]
    placed: list[tuple[Placement, np.ndarray]] = []
    for obj, cell in zip(order[:n_in_cells], cells, strict=True):
        half = footprint_half(obj)
        cx, cy = grid.centre(cell)
        yaw = _yaw_between_cameras(cx, cy) + rng.uniform(-YAW_JITTER_RAD, YAW_JITTER_RAD)
        c, sn = abs(math.cos(yaw)), abs(math.sin(yaw))
        # Room left in the cell by the turned footprint; a box turned too far does not fit: redraw.
        # GAP_M / 2 inside the cell, so objects in neighbouring cells keep GAP_M apart.
        mx = grid.cell_size_m[0] / 2 - (c * half[0] + sn * half[1]) - GAP_M / 2
        my = grid.cell_size_m[1] / 2 - (sn * half[0] + c * half[1]) - GAP_M / 2
        if mx < 0 or my < 0:
            return None
        x, y = cx + rng.uniform(-mx, mx), cy + rng.uniform(-my, my)
        placed.append((Placement(obj, float(x), float(y), float(yaw), cell), _corners(x, y, yaw, half, GAP_M / 2)))
    if not _store(order[n_in_cells:], placed, rng):
        return None
    q = tuple(float(a) for a in np.asarray(HOME_Q) + rng.uniform(-ARM_JITTER_RAD, ARM_JITTER_RAD, 6))
    fills = {}
    for o in objects:
        cap = lw.kinds[lw.kind_of(o)].capacity_ml
        if cap > 0:
            fills[o] = float(rng.uniform(0.2, 0.6) * cap)
    return ScenePlan(tuple(p for p, _ in placed), q, fills, _stir_bar_home())


def _store(objects: list[str], placed: list[tuple[Placement, np.ndarray]], rng: np.random.Generator) -> bool:
    """Put each of ``objects`` on a random compatible storage slot clear of ``placed`` (appended to
    it), with jitter, its tag toward the nearer camera; False when one finds no slot."""
    slots = [STORAGE_SLOTS[i] for i in rng.permutation(len(STORAGE_SLOTS))]
    for obj in objects:
        half = footprint_half(obj)
        for k, (sx, sy, kind) in enumerate(slots):
            if not _fits(obj, kind):
                continue
            x, y = sx + rng.uniform(-SLOT_JITTER_M, SLOT_JITTER_M), sy + rng.uniform(-SLOT_JITTER_M, SLOT_JITTER_M)
            yaw = _yaw_across(x, y) + rng.uniform(-SLOT_YAW_JITTER_RAD, SLOT_YAW_JITTER_RAD)
            quad = _corners(x, y, yaw, half, GAP_M / 2)
            if _in_strip(_corners(x, y, yaw, half, 0.0)) and not any(rects_overlap(quad, q) for _, q in placed):
                placed.append((Placement(obj, float(x), float(y), float(yaw), None), quad))
                del slots[k]
                break
        else:
            return False
    return True


def plan_with(placements: tuple[Placement, ...], arm_q_rad: tuple[float, ...], fills_ml: dict[str, float],
              rng: np.random.Generator, attempts: int = 50) -> ScenePlan:
    """A plan with these grid placements; every other object on a storage slot (as ``random_plan``
    stores them), drawn again from ``rng`` until all fit. Raises RuntimeError naming an object that
    stands on a fixed device's cell (the sim sets objects out on the table only) or when no draw fits."""
    layout = load_layout()
    equip = {e.cell for e in layout.equipment.values()}
    for p in placements:
        if p.cell in equip:
            raise RuntimeError(f"{p.object_id} stands in {p.cell}, a fixed device's cell: the sim sets objects out "
                               "on the table only")
    named = {p.object_id for p in placements}
    # the most constrained first (boxes, then tall cylinders): with few objects on the grid, storage is
    # nearly full and a random order would leave a box with only cylinder slots
    kinds = ("box", "back", "front")
    rest = sorted((o for o in load_labware().instances if o not in named), key=lambda o: sum(_fits(o, k) for k in kinds))
    if len(rest) > len(STORAGE_SLOTS):
        raise RuntimeError(f"{len(rest)} objects left for {len(STORAGE_SLOTS)} storage slots: place at least "
                           f"{len(rest) - len(STORAGE_SLOTS)} more on the grid")
    given = [(p, _corners(p.x_m, p.y_m, p.yaw_rad, footprint_half(p.object_id), GAP_M / 2)) for p in placements]
    for _ in range(attempts):
        placed = list(given)
        if _store(rest, placed, rng):
            return ScenePlan(tuple(p for p, _ in placed), arm_q_rad, fills_ml, _stir_bar_home())
    raise RuntimeError(f"no storage arrangement for the other {len(rest)} objects in {attempts} draws")
