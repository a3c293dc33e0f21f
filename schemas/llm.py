"""Messages and routes of the llm service. See schemas/keys.py for the key layout.

The protocol's JSON intermediate form is the tagged union ``Step`` (tag field ``op``, one struct per
XDL operator, canonical units in the field names). Every generator backend is constrained to it;
``services/llm/xdl.py`` renders it to XDL text deterministically and parses XDL text back into it.

Step numbers (``ValidationIssue.step``) count from 1, as in the messages shown to the user
(``step 2 (Stir): cannot stir empty vessel beaker_A``); 0 means the document, not a step.
"""

from __future__ import annotations

from typing import Literal

import msgspec

from schemas.base import Error, Message
from schemas.keys import Route

Operator = Literal["Add", "Transfer", "Stir", "HeatChill", "CleanVessel", "Move"]
OPERATORS: tuple[Operator, ...] = ("Add", "Transfer", "Stir", "HeatChill", "CleanVessel", "Move")
STATIONS: tuple[str, ...] = ("stirrer", "scale")
"""Named places a Move may target besides the grid cells G1..G12 (fixed equipment in lab_layout.json)."""

DEFAULT_STIR_SPEED_RPM = 250.0
"""Stir's stir_speed is optional in the dialect; this is the value an omitted one means."""


class _Step(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, tag_field="op"):
    pass


class Add(_Step, frozen=True, kw_only=True, tag="Add"):
    """Add ``volume_ml`` of ``reagent``, brought in from outside the workspace, to ``vessel``."""

    vessel: str
    reagent: str
    volume_ml: float


class Transfer(_Step, frozen=True, kw_only=True, tag="Transfer"):
    """Pour ``volume_ml`` from ``from_vessel`` into ``to_vessel``."""

    from_vessel: str
    to_vessel: str
    volume_ml: float


class Stir(_Step, frozen=True, kw_only=True, tag="Stir"):
    """Stir ``vessel`` on the stirrer for ``time_s`` at ``stir_speed_rpm``."""

    vessel: str
    time_s: float
    stir_speed_rpm: float = DEFAULT_STIR_SPEED_RPM


class HeatChill(_Step, frozen=True, kw_only=True, tag="HeatChill"):
    """Hold ``vessel`` at ``temp_c`` (°C) for ``time_s`` on the hotplate-stirrer."""

    vessel: str
    temp_c: float
    time_s: float


class CleanVessel(_Step, frozen=True, kw_only=True, tag="CleanVessel"):
    """Empty and rinse ``vessel``; ``solvent`` is optional."""

    vessel: str
    solvent: str | None = None


class Move(_Step, frozen=True, kw_only=True, tag="Move"):
    """This platform's extension to XDL: carry ``object`` to ``place`` (a cell G1..G12 or a station)."""

    object: str
    place: str


Step = Add | Transfer | Stir | HeatChill | CleanVessel | Move


class InventoryItem(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One object the World State knows: ``beaker_A`` of kind ``beaker`` holding ``volume_ml`` of ``reagent``.

    ``volume_ml`` is the content at the start of the protocol (0 for an empty vessel).
    """

    id: str
    kind: str
    volume_ml: float = 0.0
    reagent: str | None = None


class Inventory(Message, frozen=True, kw_only=True):
    """The objects present, as the World State reports them (fixed equipment comes from the layout)."""

    items: tuple[InventoryItem, ...]


class XdlProtocol(Message, frozen=True, kw_only=True):
    """A protocol: its canonical XDL text and the parsed steps, in order. ``summary``: the steps in plain
    words ("Transfer 4 mL from vial_A to vial_C, then Stir vial_C for 20 s"), for the user."""

    xdl: str
    steps: tuple[Step, ...]
    summary: str = ""


ValidationLayer = Literal["syntax", "existence", "feasibility"]
IssueCode = Literal[
    "malformed_xml",
    "unknown_tag",
    "missing_attribute",
    "unknown_attribute",
    "bad_value",
    "unknown_object",
    "ambiguous_object",
    "empty_vessel",
    "insufficient_volume",
    "overfill",
    "same_vessel",
    "out_of_range",
    "fixed_equipment",
    "not_a_vessel",
]


class ValidationIssue(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One reason a protocol is refused. ``step`` counts from 1 (0: the document as a whole)."""

    layer: ValidationLayer
    code: IssueCode
    step: int
    operator: str | None = None
    attribute: str | None = None
    object_id: str | None = None
    message: str


class ValidateRequest(Message, frozen=True, kw_only=True):
    """Request of ``llm/rpc/validate``: check XDL text against an inventory."""

    xdl: str
    inventory: tuple[InventoryItem, ...]


class ValidateReply(Message, frozen=True, kw_only=True):
    """Reply of ``llm/rpc/validate``. ``protocol`` is set when the text parsed (even if infeasible)."""

    ok: bool
    issues: tuple[ValidationIssue, ...] = ()
    protocol: XdlProtocol | None = None


class GenerateRequest(Message, frozen=True, kw_only=True):
    """Request of ``llm/rpc/generate``: one instruction, the inventory it may name.

    ``backend``: a generator backend name (None: the service's configured default).
    ``max_rounds``: how many times a validator refusal may go back to the backend.
    """

    text: str
    inventory: tuple[InventoryItem, ...]
    backend: str | None = None
    max_rounds: int = 3


ClarificationKind = Literal["ambiguous_object", "missing_value", "unknown_verb"]


class Reading(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One way the instruction may have been meant, as a whole protocol.

    ``text``: the protocol in plain words ("Transfer 4 mL from vial_A to vial_C"). ``xdl`` and ``steps``:
    the protocol itself, validated against the request's inventory; both are empty while ``missing`` names
    a value that the instruction does not give (a reading never makes one up), e.g. ``("time_s",)``.
    """

    text: str
    xdl: str = ""
    steps: tuple[Step, ...] = ()
    missing: tuple[str, ...] = ()


class Clarification(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A question instead of a bare refusal: what is missing or ambiguous, and the likeliest readings.

    ``kind``: ``ambiguous_object`` (words that match several objects: "the vial" with vial_A and vial_C
    present), ``missing_value`` (an operation without a value it needs: a Transfer with no volume) or
    ``unknown_verb`` (a verb the module does not know; the readings use the nearest known operators).
    ``words``: the words of the instruction the question is about. ``step``: the step it concerns,
    from 1, when the module got that far. ``operator``/``field``: the operation and the missing field
    (``volume_ml``, ``time_s``...) where known. ``question``: what to ask the user, in words.
    ``candidates``: the readings the module considers likeliest, best first (none where only the user
    can supply the value).
    """

    kind: ClarificationKind
    words: str
    question: str
    step: int | None = None
    operator: Operator | None = None
    field: str | None = None
    candidates: tuple[Reading, ...] = ()


class GenerateReply(Message, frozen=True, kw_only=True):
    """Reply of ``llm/rpc/generate``: a validated protocol, or the error and the validator's issues.

    ``clarification``: with an error, where the instruction was ambiguous or only partly understood,
    the question to ask and the readings to offer (``Reading``); a client sends the chosen one back
    (the executive's ``RunRequest.reading``) instead of retyping the instruction.
    """

    protocol: XdlProtocol | None = None
    error: Error | None = None
    issues: tuple[ValidationIssue, ...] = ()
    backend: str
    rounds: int
    clarification: Clarification | None = None


class PlacedObject(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """An object on the grid as the World State grounds it: id, kind, cell and centre (x, y) in m, base frame.

    ``position_m`` None means the centre of ``cell``.
    """

    id: str
    kind: str
    cell: str
    position_m: tuple[float, float] | None = None


ToolChoice = Literal["two_finger", "three_finger", "suction"]
GridCategory = Literal["zone", "edge"]
RearrangementCause = Literal["geometry", "feasibility", "plan_failure"]


class ReasonRequest(Message, frozen=True, kw_only=True):
    """Request of ``llm/rpc/reason``: the current and next procedure, the obstacle layout, the grid state.

    ``objects``: every object on the grid (the obstacle layout).
    ``unavailable_cells``: further cells the grid state marks as not free (besides objects and equipment).
    ``blocking``: objects that block the procedure whatever the geometric test says; each gets a
    rearrangement. ``blocking_cause`` says why: ``feasibility`` when the planner's cheap test found
    some block of the procedure without clear keyframes while they stand where they are,
    ``plan_failure`` when a plan for it failed reaching into them (the executive's replanning).
    """

    current: Step
    next: Step | None = None
    objects: tuple[PlacedObject, ...]
    unavailable_cells: tuple[str, ...] = ()
    blocking: tuple[str, ...] = ()
    blocking_cause: Literal["feasibility", "plan_failure"] = "plan_failure"


class Rearrangement(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Move ``object_id`` with ``tool`` to ``target_cell`` before the procedure.

    ``category``: ``zone`` when the next procedure needs the object (placed in its work zone),
    ``edge`` otherwise (a workspace edge cell, away from the work).
    ``cause``: ``geometry`` when the blocking test chose it before any plan, ``feasibility`` when
    the planner's feasibility test found the procedure cannot be done with it in place,
    ``plan_failure`` when a failed plan of the procedure reached into it.
    """

    object_id: str
    tool: ToolChoice
    target_cell: str
    category: GridCategory
    reason: str
    cause: RearrangementCause = "geometry"


class ReasonReply(Message, frozen=True, kw_only=True):
    """Reply of ``llm/rpc/reason``: the paper's four outputs plus every rearrangement, in order.

    ``main_tool`` None: the procedure needs no arm motion (CleanVessel is done in place).
    ``aux_tool``/``target_cell``: those of the first rearrangement (None when none is needed).
    """

    main_tool: ToolChoice | None
    rearrange: bool
    aux_tool: ToolChoice | None = None
    target_cell: str | None = None
    rearrangements: tuple[Rearrangement, ...] = ()


GENERATE = Route(
    "llm", "rpc", "generate", GenerateRequest, GenerateReply, doc="instruction -> validated XDL protocol"
)
# an XDL document is a few kB; its validation report grows with it (about 8x), so the request is capped
# below the default to keep the reply well under the reply limit
XDL_MAX_REQUEST_BYTES = 256 * 1024
VALIDATE = Route("llm", "rpc", "validate", ValidateRequest, ValidateReply, doc="3-layer XDL validator",
                 max_request_bytes=XDL_MAX_REQUEST_BYTES)
REASON = Route(
    "llm", "rpc", "reason", ReasonRequest, ReasonReply, doc="tool, rearrange?, auxiliary tool, target grid"
)

ROUTES: tuple[Route, ...] = (GENERATE, VALIDATE, REASON)
