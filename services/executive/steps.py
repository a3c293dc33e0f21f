"""The pure pieces of a run: the objects a procedure handles, its planner goal, the layout the reasoner
reads, the refusal of a procedure that fixed equipment blocks, and what a step's report keeps."""

from __future__ import annotations

from dataclasses import dataclass, field

from models import load_layout
from schemas.base import Error
from schemas.executive import PourOutcome, StepReport
from schemas.llm import Add, CleanVessel, HeatChill, Move, PlacedObject, Rearrangement, ReasonReply, Step, Stir, Transfer
from schemas.perception import WorldState
from schemas.planner import FeasibilityReply, Goal, MoveGoal, StirGoal, TransferGoal
from services.executive.ports import PortError

STIR_BAR = "stir_bar"


def step_objects(step: Step) -> tuple[str, ...]:
    """The objects a procedure manipulates (its targets: grounded without inflation)."""
    match step:
        case Transfer(from_vessel=a, to_vessel=b):
            return (a, b)
        case Move(object=o):
            return (o,)
        case Add(vessel=v) | Stir(vessel=v) | HeatChill(vessel=v) | CleanVessel(vessel=v):
            return (v,)
    raise TypeError(f"not a step: {step!r}")


def station_cell(place: str) -> str:
    """A Move's place as a grid cell: G1..G12 as is, a station as the cell it stands in."""
    equipment = load_layout().equipment
    return equipment[place].cell if place in equipment else place


def goal_for(step: Step, world: WorldState) -> Goal | None:
    """The planner goal of a procedure, or None when it needs no arm motion."""
    match step:
        case Transfer(from_vessel=a, to_vessel=b):
            return TransferGoal(from_vessel=a, to_vessel=b)
        case Move(object=o, place=p):
            return MoveGoal(object_id=o, cell=station_cell(p))
        case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
            return StirGoal(vessel=v, stir_bar=STIR_BAR, rpm=rpm, duration_s=t)
        case HeatChill(vessel=v):
            return onto(v, "stirrer", world)
        case Add(vessel=v):
            return onto(v, "scale", world)  # dispensing is closed-loop on the scale
    return None


def onto(vessel: str, station: str, world: WorldState) -> Goal | None:
    """Carry ``vessel`` onto ``station`` unless it already stands there."""
    cell = station_cell(station)
    on = {o.id: o.cell for o in world.objects}.get(vessel)
    return None if on == cell else MoveGoal(object_id=vessel, cell=cell)


def fixed_name(body: str) -> str:
    """A fixed body of the planner's world in words: equipment by its id, a tool hanging in the rack
    (``three_finger@rack``) as that."""
    tool, at, where = body.partition("@")
    return f"the {tool} tool hanging in the {where}" if at else body


def refuse_fixed(feas: FeasibilityReply, what: str) -> None:
    """Raise PortError (``infeasible``, naming the equipment in ``object_id`` and the message) when a
    block of ``feas`` has no clear draw, no movable neighbour that would free it, and fixed bodies
    (``fixed_by``) that would: no rearrangement can make ``what`` possible."""
    for b in feas.blocks:
        if b.clear or b.freed_by or not b.fixed_by:
            continue
        names = ", ".join(fixed_name(f) for f in b.fixed_by)
        raise PortError(Error(code="infeasible", object_id=b.fixed_by[0], service="planner",
                              message=f"{what} is refused: the {b.operator} of {b.object_id} has no clear keyframes in "
                              f"{b.drawn} draws with {names} where {'they stand' if len(b.fixed_by) > 1 else 'it stands'}, "
                              "and fixed equipment is never moved"))


def layout_of(world: WorldState) -> tuple[PlacedObject, ...]:
    """The obstacle layout the reasoner reads: every object that stands in a grid cell."""
    return tuple(
        PlacedObject(id=o.id, kind=o.kind, cell=o.cell, position_m=(o.pose.position_m[0], o.pose.position_m[1]))
        for o in world.objects if o.cell is not None
    )


@dataclass
class StepLog:
    index: int
    operator: str
    decision: ReasonReply | None = None
    tool_changes: list[str] = field(default_factory=list)
    rearrangements: list[Rearrangement] = field(default_factory=list)
    planning_time_s: float = 0.0
    plan_attempts: int = 0
    pour: PourOutcome | None = None
    replanned: list[str] = field(default_factory=list)  # objects moved because a plan reached into them
    cleared: list[str] = field(default_factory=list)  # objects moved because the feasibility test named them
    targets: tuple[str, ...] = ()  # the procedure's own objects: no failed plan moves them out of the way

    def report(self, status: str, error: Error | None = None) -> StepReport:
        return StepReport(index=self.index, operator=self.operator, status=status,  # type: ignore[arg-type]
                          decision=self.decision, tool_changes=tuple(self.tool_changes),
                          rearrangements=tuple(self.rearrangements), planning_time_s=round(self.planning_time_s, 4),
                          plan_attempts=self.plan_attempts, pour=self.pour, error=error)
