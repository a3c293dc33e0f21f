"""A kinematic dry-run lab: Algorithm 1 in one process, with real XDL generation, reasoning and planning
and no execution physics.

    lab = DryRunLab(world, q_start)              # Perception and Skills over an in-memory World State
    wf = Workflow("dry", language=InProcessLanguage(), perception=lab, planner=InProcessPlanner(),
                  skills=lab, lab=Notebook(inventory), progress=lambda p: None)
    report = wf.run("move bottle_A to G4")

Execution is kinematic and exact: ``execute`` takes a plan as done, every object in ``plan.placed``
stands at its planned pose and the arm at the plan's last point; a pour pours exactly its target.
``change_tool`` only mounts the tool: the skills service plans its rack moves itself
(``services/skills/toolchange.py``), not through the executive's Planner, so no rack plan is made here
and the arm stays where it was. Add, stir, heat and clean are recorded in ``calls``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import msgspec

from models import load_layout
from schemas.base import Error
from schemas.executive import PourOutcome
from schemas.llm import (
    GenerateReply,
    GenerateRequest,
    InventoryItem,
    ReasonReply,
    ReasonRequest,
    ValidateReply,
    ValidateRequest,
)
from schemas.perception import ObjectState, WorldState
from schemas.planner import CARRY_TILT_LIMIT_DEG, FeasibilityReply, Goal, PlanReply, PlanRequest
from schemas.skills import PourSpec
from services.executive.ports import Joints, PortError
from services.llm.service import LlmConfig, LlmCore
from services.planner.feasibility import check as check_feasibility
from services.planner.optimizer import OptimizerCfg
from services.planner.planner import plan as plan_motion
from services.runtime import ServiceError

R = TypeVar("R")
T = TypeVar("T")
NON_TARGET_INFLATE_M = 0.01
"""Perception's default collision margin for an object the procedure does not manipulate
(services/perception/world_state.py WorldStateConfig.inflate_m)."""


def regrid(world: WorldState, objects: tuple[ObjectState, ...]) -> WorldState:
    """``world`` with these objects, each one's cell recomputed from its pose and the grid rebuilt
    (a cell names the object whose centre is nearest the cell's centre, as perception does)."""
    grid = load_layout().grid
    placed = tuple(msgspec.structs.replace(o, cell=grid.cell_at(o.pose.position_m[0], o.pose.position_m[1]))
                   for o in objects)
    cells: dict[str, str | None] = {c: None for c in world.grid} if world.grid else {}
    best: dict[str, float] = {}
    for o in placed:
        if o.cell is None:
            continue
        cx, cy = grid.centre(o.cell)
        d = (o.pose.position_m[0] - cx) ** 2 + (o.pose.position_m[1] - cy) ** 2
        if o.cell not in best or d < best[o.cell]:
            best[o.cell], cells[o.cell] = d, o.id
    return msgspec.structs.replace(world, objects=placed, grid=cells)


@dataclass
class DryRunLab:
    """The Perception and Skills ports over one in-memory World State (see the module docstring).

    ``world``: the lab now (its ``errors`` are ignored); ``q``: the arm's joints (rad); ``tool``: the
    mounted tool (None: bare flange); ``calls``: every skill call, in order; ``unplaced``: ids a plan
    placed that the World State does not list (the stir bar, which carries no tag)."""

    world: WorldState
    q: Joints
    tool: str | None = None
    calls: list[str] = field(default_factory=list)
    unplaced: list[str] = field(default_factory=list)

    # Perception
    def ground(self, targets: tuple[str, ...], required: tuple[str, ...], mounted_tool: str | None) -> WorldState:
        """The current World State, targets without and every other object with perception's margin;
        an ``unavailable`` error for each required object that is not in the lab."""
        objects = tuple(msgspec.structs.replace(o, is_target=o.id in targets,
                                                inflate_m=0.0 if o.id in targets else NON_TARGET_INFLATE_M,
                                                source="fused", cameras=("cam1", "cam2"))
                        for o in self.world.objects)
        present = {o.id for o in objects}
        errors = tuple(Error(code="unavailable", object_id=o, service="perception",
                             message=f"{o} is not in the dry-run World State")
                       for o in required if o not in present)
        return msgspec.structs.replace(self.world, objects=objects, mounted_tool=mounted_tool, errors=errors)

    # Skills
    def mounted_tool(self) -> str | None:
        return self.tool

    def joints(self) -> Joints:
        return self.q

    def change_tool(self, tool: str) -> None:
        self.calls.append(f"tool {tool}")
        self.tool = tool

    def execute(self, plan: PlanReply, pour: PourSpec | None) -> PourOutcome | None:
        """Take the plan as done: objects to ``plan.placed``, the arm to its last point. Raises
        PortError (``invalid_request``) for an empty trajectory."""
        if not plan.points:
            raise PortError(Error(code="invalid_request", service="skills", message="the plan has no points"))
        self.calls.append("execute " + "-".join(s.operator for s in plan.segments))
        poses = {p.object_id: p.pose for p in plan.placed}
        known = {o.id for o in self.world.objects}
        self.unplaced += [oid for oid in poses if oid not in known]
        objects = tuple(msgspec.structs.replace(o, pose=poses[o.id]) if o.id in poses else o
                        for o in self.world.objects)
        self.world = regrid(self.world, objects)
        self.q = plan.points[-1].q_rad
        if pour is None:
            return None
        self.calls.append(f"pour {pour.target_g:g} g {pour.source} -> {pour.target}")
        return PourOutcome(target_g=pour.target_g, poured_g=pour.target_g, error_g=0.0)

    def add(self, vessel: str, reagent: str, volume_ml: float) -> None:
        self.calls.append(f"add {volume_ml:g} mL {reagent} -> {vessel}")

    def stir(self, vessel: str, rpm: float, time_s: float) -> None:
        self.calls.append(f"stir {vessel} {rpm:g} rpm {time_s:g} s")

    def heat(self, vessel: str, temp_c: float, time_s: float) -> None:
        self.calls.append(f"heat {vessel} {temp_c:g} C {time_s:g} s")

    def clean(self, vessel: str) -> None:
        self.calls.append(f"clean {vessel}")

    def stop(self) -> None:
        self.calls.append("stop")

    def cell_of(self, object_id: str) -> str | None:
        """The cell ``object_id`` stands in now. Raises KeyError naming an unknown id."""
        for o in self.world.objects:
            if o.id == object_id:
                return o.cell
        raise KeyError(f"{object_id} is not in the dry-run World State")


class InProcessLanguage:
    """The llm service's core (generator, validator, Action Reasoner) called in-process; a refusal
    the service would answer with an Error raises PortError carrying it."""

    def __init__(self, backend: str = "parser", max_rounds: int = 3) -> None:
        self.core = LlmCore(LlmConfig(backend=backend, max_rounds=max_rounds))
        self.backend = backend

    @staticmethod
    def _call(fn: Callable[[R], T], request: R) -> T:
        try:
            return fn(request)
        except ServiceError as exc:
            raise PortError(msgspec.structs.replace(exc.error, service=exc.error.service or "llm")) from None

    def generate(self, text: str, inventory: tuple[InventoryItem, ...]) -> GenerateReply:
        return self._call(self.core.generate, GenerateRequest(text=text, inventory=inventory, backend=self.backend))

    def validate(self, xdl: str, inventory: tuple[InventoryItem, ...]) -> ValidateReply:
        return self._call(self.core.validate, ValidateRequest(xdl=xdl, inventory=inventory))

    def reason(self, request: ReasonRequest) -> ReasonReply:
        return self._call(self.core.reason, request)


@dataclass(frozen=True)
class PlanCall:
    """One planner call: the goal type, the tool, wall time (s), and the Error's code/message on failure."""

    goal: str
    tool: str
    time_s: float
    code: str = ""
    message: str = ""

    @property
    def ok(self) -> bool:
        return not self.code


@dataclass
class InProcessPlanner:
    """The Planner port over ``services.planner.planner.plan``. ``particles``: 0 = the planner's default;
    ``time_budget_s``: per call, as the executive's requests carry it; ``max_tilt_deg``: the carry
    bound planned to (the request's default; the running executive asks for
    ``adapters.PLANNED_CARRY_TILT_DEG``); ``calls``: every call made."""

    particles: int = 0
    time_budget_s: float = 60.0
    max_tilt_deg: float = CARRY_TILT_LIMIT_DEG
    cfg: OptimizerCfg | None = None
    calls: list[PlanCall] = field(default_factory=list)

    def call_log(self) -> list[dict[str, object]]:
        """Every call so far as plain data (goal, tool, time in s to the ms, error code), for a benchmark's JSON."""
        return [{"goal": c.goal, "tool": c.tool, "time_s": round(c.time_s, 3), "code": c.code} for c in self.calls]

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> PlanReply:
        req = PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=q_start, seed=seed,
                          particles=self.particles, time_budget_s=self.time_budget_s, max_tilt_deg=self.max_tilt_deg)
        t0 = time.perf_counter()
        r = plan_motion(req, self.cfg)
        dt = time.perf_counter() - t0
        if isinstance(r, Error):
            self.calls.append(PlanCall(type(goal).__name__, tool, dt, r.code, r.message))
            raise PortError(r)
        self.calls.append(PlanCall(type(goal).__name__, tool, dt))
        return r

    def feasibility(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> FeasibilityReply:
        req = PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=q_start, seed=seed)
        r = check_feasibility(req, cfg=self.cfg)
        if isinstance(r, Error):
            raise PortError(r)
        return r
