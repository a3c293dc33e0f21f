"""In-memory stand-ins for the executive's ports: they record every call and fail on request."""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas.base import Error, Pose
from schemas.executive import PourOutcome
from schemas.llm import (
    GenerateReply,
    InventoryItem,
    Rearrangement,
    ReasonReply,
    ReasonRequest,
    Step,
    ValidateReply,
    ValidationIssue,
    XdlProtocol,
)
from schemas.perception import EquipmentState, ObjectState, Primitive, WorldState
from schemas.planner import (
    BlockFeasibility,
    FeasibilityReply,
    Goal,
    PlacedObject,
    PlanReply,
    PlanStats,
    Segment,
    TrajectoryPoint,
)
from schemas.skills import PourSpec
from services.executive.ports import Joints, PortError

Q0: Joints = (0.0, -1.0, 1.0, 0.0, 1.5, 0.0)


@dataclass
class FakeLanguage:
    steps: tuple[Step, ...]
    issues: tuple[ValidationIssue, ...] = ()
    decisions: dict[str, ReasonReply] = field(default_factory=dict)
    calls: list[str] = field(default_factory=list)
    declines: bool = False  # objects named as blocking are left where they stand

    def generate(self, text: str, inventory: tuple[InventoryItem, ...]) -> GenerateReply:
        self.calls.append("generate")
        return GenerateReply(protocol=XdlProtocol(xdl="<XDL/>", steps=self.steps), backend="fake", rounds=1)

    def validate(self, xdl: str, inventory: tuple[InventoryItem, ...]) -> ValidateReply:
        self.calls.append("validate")
        return ValidateReply(ok=not self.issues, issues=self.issues)

    def reason(self, request: ReasonRequest) -> ReasonReply:
        op = type(request.current).__name__
        default = {"Transfer": "two_finger", "Move": "three_finger", "Stir": "three_finger",
                   "HeatChill": "three_finger"}.get(op)
        if request.blocking:  # these block the procedure: each goes to a free edge cell
            self.calls.append(f"reason {op} blocking {', '.join(request.blocking)}"
                              + (" (feasibility)" if request.blocking_cause == "feasibility" else ""))
            moves = tuple(Rearrangement(object_id=b, tool="suction", target_cell="G12", category="edge",
                                        reason=f"{op} is blocked by {b}", cause=request.blocking_cause)
                          for b in request.blocking if not self.declines)
            return ReasonReply(main_tool=default, rearrange=bool(moves), aux_tool="suction" if moves else None,  # type: ignore[arg-type]
                               target_cell="G12" if moves else None, rearrangements=moves)
        self.calls.append(f"reason {op}")
        return self.decisions.get(op, ReasonReply(main_tool=default, rearrange=False))  # type: ignore[arg-type]


@dataclass
class FakePerception:
    cells: dict[str, str]
    unseen: set[str] = field(default_factory=set)
    equipment: tuple[str, ...] = ()  # fixed equipment ids, e.g. ("stirrer", "scale")
    calls: list[tuple[str, ...]] = field(default_factory=list)
    required: list[tuple[str, ...]] = field(default_factory=list)

    def ground(self, targets: tuple[str, ...], required: tuple[str, ...], mounted_tool: str | None) -> WorldState:
        self.calls.append(targets)
        self.required.append(required)
        # an unseen object keeps its last validated pose ("tracked") unless a boundary targets or requires it
        objects = tuple(
            ObjectState(id=o, kind=o.rsplit("_", 1)[0], pose=Pose(position_m=(0.4, 0.0, 0.05)),
                        primitive=Primitive(kind="cylinder", radius_m=0.03, height_m=0.1),
                        inflate_m=0.0 if o in targets else 0.01,
                        is_target=o in targets, cell=c, source="tracked" if o in self.unseen else "fused",
                        cameras=() if o in self.unseen else ("cam1", "cam2"), seen_ns=0)
            for o, c in self.cells.items())
        errors = tuple(Error(code="unavailable", object_id=o, message=f"{o} is not seen by either camera")
                       for o in sorted(set(targets) | set(required)) if o in self.unseen)
        fixed = tuple(EquipmentState(id=e, kind=e, cell="G8", pose=Pose(position_m=(0.6, 0.09, 0.05)),
                                     primitive=Primitive(kind="box", size_m=(0.2, 0.2, 0.1))) for e in self.equipment)
        return WorldState(objects=objects, equipment=fixed, mounted_tool=mounted_tool,
                          grid={c: o for o, c in self.cells.items()}, errors=errors)


@dataclass
class FakePlanner:
    fail_first: int = 0
    fail_parks: int = 0  # the first this many ParkGoal plans fail
    # a step's plans fail reaching into the first of these until a Move plan takes it away
    blocked_by: list[str] = field(default_factory=list)
    # the feasibility test finds no clear Pick of a step's object while the first of these stands
    # where it is, until a Move plan takes it away
    infeasible_with: list[str] = field(default_factory=list)
    feasibility_down: bool = False  # the feasibility rpc answers with an error
    # the feasibility test finds no clear Pick of a step's object because of this fixed equipment
    # (and no neighbour), for the goals of these kinds
    fixed_block: str = ""
    fixed_goals: tuple[str, ...] = ("TransferGoal",)
    goals: list[tuple[str, str]] = field(default_factory=list)
    checks: list[tuple[str, str]] = field(default_factory=list)  # the feasibility tests asked for
    worlds: list[WorldState] = field(default_factory=list)

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> PlanReply:
        self.goals.append((type(goal).__name__, tool))
        self.worlds.append(world)
        if self.fail_first > 0:
            self.fail_first -= 1
            raise PortError(Error(code="planning_failed", service="planner",
                                  message="no particle satisfied upright (J_up) at the carry waypoints"))
        kind = type(goal).__name__
        moving = getattr(goal, "object_id", "")
        if self.blocked_by and kind != "ParkGoal" and moving not in self.blocked_by:
            raise PortError(Error(code="planning_failed", service="planner", object_id=self.blocked_by[0],
                                  message=f"no particle satisfied robot_world (0 particles satisfied it); closest "
                                  f"particle: the grip reaches 4.0 mm into {self.blocked_by[0]} during Pick"))
        if moving in self.blocked_by:
            self.blocked_by.remove(moving)
        if moving in self.infeasible_with:
            self.infeasible_with.remove(moving)
        if kind == "ParkGoal" and self.fail_parks > 0:
            self.fail_parks -= 1
            raise PortError(Error(code="timeout", service="planner", message="no plan within 60 s"))
        ops = (["MoveFree", "SidePick", "MoveHolding", "Pour", "MoveHolding", "Place"] if kind == "TransferGoal"
               else ["MoveFree"] if kind == "ParkGoal" else ["MoveFree", "Pick", "MoveHolding", "Place"])
        pts = tuple(TrajectoryPoint(t_s=0.1 * k, q_rad=q_start) for k in range(len(ops) + 1))
        held = getattr(goal, "object_id", "") or getattr(goal, "from_vessel", "")
        segs = tuple(Segment(operator=o, start=k, end=k + 1, holding=held if o == "MoveHolding" else "")  # type: ignore[arg-type]
                     for k, o in enumerate(ops))
        placed = (PlacedObject(object_id=held, pose=Pose(position_m=(0.3, -0.27, 0.07))),) if held else ()
        return PlanReply(points=pts, segments=segs, placed=placed,
                         stats=PlanStats(attempts=1, planning_time_s=0.01, particles=8, steps=10,
                                         satisfied_particles=8, max_tilt_deg=1.0))


    def feasibility(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> FeasibilityReply:
        self.checks.append((type(goal).__name__, tool))
        if self.feasibility_down:
            raise PortError(Error(code="unavailable", service="planner", message="no planner answers feasibility"))
        subject = getattr(goal, "object_id", "") or getattr(goal, "from_vessel", "") or getattr(goal, "vessel", "")
        blocked = bool(self.infeasible_with) and type(goal).__name__ != "ParkGoal" and subject not in self.infeasible_with
        if self.fixed_block and type(goal).__name__ in self.fixed_goals:
            pick = BlockFeasibility(operator="pick", object_id=subject, clear=0, drawn=2048, fixed_by=(self.fixed_block,))
            return FeasibilityReply(blocks=(pick,))
        pick = BlockFeasibility(operator="pick", object_id=subject, clear=0 if blocked else 40, drawn=128,
                                freed_by=(self.infeasible_with[0],) if blocked else ())
        return FeasibilityReply(blocks=(pick,), blocking=pick.freed_by)


@dataclass
class FakeSkills:
    tool: str | None = None
    pour_error_g: float = -0.05
    calls: list[str] = field(default_factory=list)
    fail_on: str = ""
    on_execute: object = None
    pours: list[PourSpec] = field(default_factory=list)

    def mounted_tool(self) -> str | None:
        return self.tool

    def joints(self) -> Joints:
        return Q0

    def _do(self, what: str) -> None:
        self.calls.append(what)
        if self.fail_on and what.startswith(self.fail_on):
            raise PortError(Error(code="execution_failed", service="skills", message=f"{what}: tracking error"))

    def change_tool(self, tool: str) -> None:
        self._do(f"tool {tool}")
        self.tool = tool

    def execute(self, plan: PlanReply, pour: PourSpec | None) -> PourOutcome | None:
        self._do("execute " + "-".join(s.operator for s in plan.segments))
        if callable(self.on_execute):
            self.on_execute()
        if pour is None:
            return None
        self.pours.append(pour)
        err = self.pour_error_g
        return PourOutcome(target_g=pour.target_g, poured_g=pour.target_g + err, error_g=err)

    def add(self, vessel: str, reagent: str, volume_ml: float) -> None:
        self._do(f"add {vessel}")

    def stir(self, vessel: str, rpm: float, time_s: float) -> None:
        self._do(f"stir {vessel} {rpm:g} {time_s:g}")

    def heat(self, vessel: str, temp_c: float, time_s: float) -> None:
        self._do(f"heat {vessel} {temp_c:g}")

    def clean(self, vessel: str) -> None:
        self._do(f"clean {vessel}")

    def stop(self) -> None:
        self.calls.append("stop")


@dataclass
class FakeLab:
    items: tuple[InventoryItem, ...]
    densities: dict[str, float] = field(default_factory=lambda: {"water": 1.0, "ethanol": 0.789})

    def inventory(self) -> tuple[InventoryItem, ...]:
        return self.items

    applied: list[str] = field(default_factory=list)

    def density_g_per_ml(self, reagent: str | None) -> float:
        return self.densities.get(reagent or "water", 1.0)

    def apply(self, step: Step, pour: PourOutcome | None) -> None:
        self.applied.append(type(step).__name__)


def rearrange(obj: str, tool: str, cell: str) -> Rearrangement:
    return Rearrangement(object_id=obj, tool=tool, target_cell=cell, category="edge",  # type: ignore[arg-type]
                         reason=f"{obj} blocks the approach")
