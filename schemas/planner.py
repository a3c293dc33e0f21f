"""Messages and routes of the planner service. See schemas/keys.py for the key layout.

The planner takes a World State (what perception grounded at a procedure boundary), a goal (one
XDL procedure, or a rearrangement) and the mounted tool, and replies with a time-parameterised
joint trajectory whose segments carry operator labels, or with an ``Error``.

Frames: every pose is ``T_base_obj`` in the arm base frame (x forward, y left, z up, origin at the
arm base on the table top). A cylinder's frame is at its geometric centre with z along its axis;
a box's frame is at its centre.
"""

from __future__ import annotations

from typing import Literal

from schemas.base import Header, Message, Pose
from schemas.keys import Route
from schemas.perception import WorldState

OperatorName = Literal[
    "MoveFree", "Pick", "SidePick", "MoveHolding", "Pour", "Place", "Stir", "Dock", "Retreat"
]
RackAction = Literal["dock", "retreat"]

PREDOCK_M = 0.25
"""Height (m) of the pre-dock pose's flange above the coupling face of a rack slot. 0.25 m puts the
tip of the longest tool (three_finger, 0.17 m) 8 cm above the parked tools, whose bodies hang below
their coupling faces: the planner's sphere model leaves a tool's fingers out (they must open around
a grasped object), so a move that starts beside the rack must start above it (measured: at 0.10 m
the three-finger's fingers touched the parked suction cup on the way out)."""

STIR_BAR_ID = "stir_bar"
"""The lab's one magnetic stir bar (``models/labware.json`` ``stir_bar``). It carries no tag, so a
World State normally lacks it; the planner then takes it from its registered home pose."""


class TransferGoal(Message, frozen=True, kw_only=True, tag="transfer"):
    """XDL Transfer: pour from ``from_vessel`` into ``to_vessel``, then put ``from_vessel`` back
    in ``return_cell`` ("" = where it stood)."""

    from_vessel: str
    to_vessel: str
    return_cell: str = ""


class MoveGoal(Message, frozen=True, kw_only=True, tag="move"):
    """XDL Move (and a rearrangement): carry ``object_id`` upright into grid cell ``cell``."""

    object_id: str
    cell: str


class StirGoal(Message, frozen=True, kw_only=True, tag="stir"):
    """XDL Stir: the vessel must stand on the stirrer with the stir bar in it. The planner moves the
    vessel onto the stirrer if it is not there and drops ``stir_bar`` ("" = none; normally
    ``STIR_BAR_ID``) into its opening; the stirring itself is a device operation with no motion."""

    vessel: str
    stir_bar: str = ""
    rpm: float = 0.0
    duration_s: float = 0.0


class RackGoal(Message, frozen=True, kw_only=True, tag="rack"):
    """A tool-rack motion for a tool change at ``tool``'s slot (``models/lab_layout.json``
    ``tool_rack.slots``; the slot position is where that tool's coupling face sits, face down).

    dock: a collision-free MoveFree to the pre-dock pose (flange pointing down, ``PREDOCK_M``
    above the coupling face), then a straight vertical descent (Dock) until the flange meets the
    coupling face. retreat: a straight vertical ascent (Retreat) from the coupling face back to
    the pre-dock pose; the request's ``q_start_rad`` must have the flange on the coupling face.
    The request's ``tool`` is what the flange carries during the motion ("" = bare flange)."""

    tool: str
    action: RackAction


class ParkGoal(Message, frozen=True, kw_only=True, tag="park"):
    """A collision-free MoveFree to the park configuration (``models/lab_layout.json``
    ``park_q_rad``), where the arm blocks neither camera's view of the grid; nothing is held."""


Goal = TransferGoal | MoveGoal | StirGoal | RackGoal | ParkGoal


CARRY_TILT_LIMIT_DEG = 5.0
"""A carried vessel stays within this of upright (the paper's bound; ``PlanRequest.max_tilt_deg``'s default)."""


class PlanRequest(Message, frozen=True, kw_only=True):
    """Request of ``planner/rpc/plan``.

    world: the World State perception grounded (``schemas.perception.WorldState``); a World State
        with ``errors`` is refused. tool: the end-effector mounted during the motion ("" = bare
        flange, only for a ``RackGoal``). q_start_rad: the arm's current joints (j1..j6).
    particles/max_steps: the optimiser's budget (0 = the planner's configured default)."""

    header: Header = Header()
    world: WorldState
    goal: Goal
    tool: str
    q_start_rad: tuple[float, float, float, float, float, float]
    max_tilt_deg: float = CARRY_TILT_LIMIT_DEG
    particles: int = 0
    max_steps: int = 0
    seed: int = 0
    time_budget_s: float = 60.0


class TrajectoryPoint(Message, frozen=True, kw_only=True):
    t_s: float
    q_rad: tuple[float, float, float, float, float, float]


class Segment(Message, frozen=True, kw_only=True):
    """Points ``start``..``end`` (inclusive) of the trajectory belong to one operator.
    ``holding``: the id of the object in the gripper during it, "" when empty."""

    operator: OperatorName
    start: int
    end: int
    object_id: str = ""
    holding: str = ""
    tilt_deg: float = 0.0
    """Pour segments only: the held vessel's tilt (deg) about its lip at the segment's end. A Pour
    segment's points are evenly spaced in tilt about the lip, which stays over the target's opening:
    the first tilts from upright to ``tilt_deg``, the second back to upright."""


class PlanStats(Message, frozen=True, kw_only=True):
    attempts: int
    planning_time_s: float
    particles: int
    steps: int
    satisfied_particles: int
    max_tilt_deg: float


class PlacedObject(Message, frozen=True, kw_only=True):
    """Where a plan leaves an object it moves (``T_base_obj``), as planned, not as seen."""

    object_id: str
    pose: Pose


class PlanReply(Message, frozen=True, kw_only=True):
    """Reply of ``planner/rpc/plan``: the trajectory (failures reply with ``schemas.base.Error``),
    and where it leaves each object it moves."""

    header: Header = Header()
    joint_names: tuple[str, ...] = ("j1", "j2", "j3", "j4", "j5", "j6")
    points: tuple[TrajectoryPoint, ...]
    segments: tuple[Segment, ...]
    stats: PlanStats
    placed: tuple[PlacedObject, ...] = ()


class BlockFeasibility(Message, frozen=True, kw_only=True):
    """One operator block of a goal's skeleton (``pick``, ``place``, ``drop``, ...) and the object it
    handles: ``clear`` of ``drawn`` parameter draws have keyframes with an IK branch clear of the
    static world; where none has, ``freed_by`` names the neighbours whose absence gives clear ones,
    and ``fixed_by`` what never moves (the stirrer, the scale, a tool hanging in the rack) whose
    absence would: named only when no neighbour frees the block, after every round of draws."""

    operator: str
    object_id: str
    clear: int
    drawn: int
    freed_by: tuple[str, ...] = ()
    fixed_by: tuple[str, ...] = ()


class FeasibilityReply(Message, frozen=True, kw_only=True):
    """Reply of ``planner/rpc/feasibility`` (the request is a PlanRequest; its budget and particles are
    not used): every block's test, and ``blocking``, the neighbours that some block cannot be done
    without moving (the union of the blocks' ``freed_by``)."""

    header: Header = Header()
    blocks: tuple[BlockFeasibility, ...]
    blocking: tuple[str, ...] = ()
    seconds: float = 0.0


PLAN = Route("planner", "rpc", "plan", PlanRequest, PlanReply, doc="World State + goal + tool -> trajectory")
FEASIBILITY = Route("planner", "rpc", "feasibility", PlanRequest, FeasibilityReply,
                    doc="which blocks of a goal have clear keyframes, and which neighbours block the others")

ROUTES: tuple[Route, ...] = (PLAN, FEASIBILITY)
