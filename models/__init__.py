"""The lab's fixed description: the FR5 arm, the tools, the labware registry and the layout.

These are hardware facts, read by every service that needs them (the sim builds its scene from
them, the planner its kinematics and geometry, perception its tag registry, the validator its
capacities), so no two services can disagree about the lab.

    from models import ARM_MJCF, load_labware, load_layout, load_reagents, load_tools
"""

from __future__ import annotations

import functools
import math
import pathlib
from typing import Literal

import msgspec

HERE = pathlib.Path(__file__).resolve().parent
ARM_MJCF = HERE / "fr5.xml"
ARM_JOINTS: tuple[str, ...] = ("j1", "j2", "j3", "j4", "j5", "j6")
FLANGE_SITE = "flange"

ToolName = Literal["two_finger", "three_finger", "suction"]
TOOL_NAMES: tuple[ToolName, ...] = ("two_finger", "three_finger", "suction")
CELLS: tuple[str, ...] = tuple(f"G{i}" for i in range(1, 13))
# the lab sets grid objects out with their tag within this much of facing both cameras
# (``Layout.yaw_facing_cameras``): the sim's scenes and the benchmarks' scenes alike
SET_OUT_YAW_JITTER_RAD = math.radians(15)


class _Doc(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=False):
    pass


class Tool(_Doc, frozen=True, kw_only=True):
    flange_to_tcp_m: float
    max_grip_width_m: float
    grasp: Literal["side", "top", "suction"]
    mass_kg: float


class Tools(_Doc, frozen=True, kw_only=True):
    tools: dict[str, Tool]


class LabwareKind(_Doc, frozen=True, kw_only=True):
    primitive: Literal["cylinder", "box"]
    capacity_ml: float
    mass_empty_kg: float
    tag_side_m: float
    tag_z_m: float
    graspable: tuple[str, ...]
    radius_m: float = 0.0
    height_m: float = 0.0
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    opening_radius_m: float = 0.0

    @property
    def full_height_m(self) -> float:
        return self.height_m if self.primitive == "cylinder" else self.size_m[2]

    @property
    def footprint_width_m(self) -> float:
        """The widest horizontal extent: what a gripper must span."""
        return 2 * self.radius_m if self.primitive == "cylinder" else max(self.size_m[0], self.size_m[1])


class StirBar(_Doc, frozen=True, kw_only=True):
    """The magnetic stir bar: a capsule of ``radius_m`` along its local x with ``half_length_m``
    (cylinder part); ``home_m``: (x, y) in the base frame where it lies after every reset."""

    radius_m: float
    half_length_m: float
    mass_kg: float
    home_m: tuple[float, float]


class Labware(_Doc, frozen=True, kw_only=True):
    kinds: dict[str, LabwareKind]
    instances: dict[str, int]
    stir_bar: StirBar

    def kind_of(self, object_id: str) -> str:
        """``beaker_A`` -> ``beaker``. Raises KeyError naming the id when it is not registered."""
        if object_id not in self.instances:
            raise KeyError(f"unknown object {object_id!r}")
        return object_id.rsplit("_", 1)[0]


class Grid(_Doc, frozen=True, kw_only=True):
    rows_x_m: tuple[float, float, float]
    cols_y_m: tuple[float, float, float, float]
    cell_size_m: tuple[float, float]

    def centre(self, cell: str) -> tuple[float, float]:
        """Centre (x, y) in m of a cell ``G1``..``G12``. Raises ValueError naming the cell."""
        if cell not in CELLS:
            raise ValueError(f"unknown grid cell {cell!r}; cells are G1..G12")
        i = CELLS.index(cell)
        return self.rows_x_m[i // 4], self.cols_y_m[i % 4]

    def cell_at(self, x: float, y: float) -> str | None:
        """The cell whose rectangle holds (x, y), or None off the grid."""
        hx, hy = self.cell_size_m[0] / 2, self.cell_size_m[1] / 2
        for cell in CELLS:
            cx, cy = self.centre(cell)
            if abs(x - cx) <= hx and abs(y - cy) <= hy:
                return cell
        return None


class Equipment(_Doc, frozen=True, kw_only=True):
    cell: str
    kind: str
    size_m: tuple[float, float, float]
    primitive: Literal["box", "cylinder"]


class Layout(_Doc, frozen=True, kw_only=True):
    table: dict[str, object]
    arm_base_m: tuple[float, float, float]
    park_q_rad: tuple[float, float, float, float, float, float]
    grid: Grid
    equipment: dict[str, Equipment]
    tool_rack: dict[str, object]
    storage: dict[str, object]
    cameras: dict[str, object]

    def yaw_facing_cameras(self, x: float, y: float) -> float:
        """Yaw (rad) that turns an object's tag (its +x) at (x, y) to the bisector of the two
        cameras' bearings, so that both see it."""
        vx = vy = 0.0
        for name in ("cam1", "cam2"):
            c = self.cameras[name]
            assert isinstance(c, dict)
            wx, wy = c["position_m"][0] - x, c["position_m"][1] - y
            n = math.hypot(wx, wy)
            vx, vy = vx + wx / n, vy + wy / n
        return math.atan2(vy, vx)

    def rack_slot(self, tool: str) -> tuple[float, float, float]:
        slots = self.tool_rack["slots"]
        assert isinstance(slots, dict)
        if tool not in slots:
            raise ValueError(f"unknown tool {tool!r}; tools: {', '.join(sorted(slots))}")
        x, y, z = slots[tool]
        return float(x), float(y), float(z)


class Reagent(_Doc, frozen=True, kw_only=True):
    density_g_ml: float
    viscosity_cp: float


class Reagents(_Doc, frozen=True, kw_only=True):
    reagents: dict[str, Reagent]

    def get(self, name: str) -> Reagent:
        """The reagent ``name``. Raises KeyError listing the known ones."""
        if name not in self.reagents:
            raise KeyError(f"unknown reagent {name!r}; reagents: {', '.join(self.reagents)}")
        return self.reagents[name]


@functools.cache
def load_reagents() -> Reagents:
    return msgspec.json.decode((HERE / "reagents.json").read_bytes(), type=Reagents)


@functools.cache
def load_layout() -> Layout:
    return msgspec.json.decode((HERE / "lab_layout.json").read_bytes(), type=Layout)


@functools.cache
def load_labware() -> Labware:
    return msgspec.json.decode((HERE / "labware.json").read_bytes(), type=Labware)


@functools.cache
def load_tools() -> Tools:
    return msgspec.json.decode((HERE / "tools.json").read_bytes(), type=Tools)
