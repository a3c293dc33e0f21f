"""Messages and routes of the executive: one instruction in, progress events, a final report out.

``executive/rpc/run`` follows the action pattern: it replies ``RunAccepted`` at once with a run id;
``RunProgress`` events follow on ``executive/event/progress`` and one ``RunReport`` on
``executive/event/report`` (also fetchable with ``executive/rpc/report``). Step numbers count
from 1, as in the validator's messages; 0 means the run as a whole (generate, validate).
"""

from __future__ import annotations

from typing import Literal

import msgspec

from schemas.base import Error, Header, Message
from schemas.keys import RUN_RATE, Route
from schemas.llm import Clarification, Reading, Rearrangement, ReasonReply

Phase = Literal[
    "generate", "validate", "reason", "tool_change", "rearrange", "ground", "feasibility", "plan", "execute", "park",
    "finish",
]
RunStatus = Literal["running", "succeeded", "failed", "cancelled"]


class RunRequest(Message, frozen=True, kw_only=True):
    """Request of ``executive/rpc/run``: the instruction, as the chemist typed it.

    ``reading``: the reading the chemist chose from an earlier report's ``clarification`` (one reply
    confirms it): its XDL is validated against the lab's inventory now and run, instead of generating
    from ``text`` again; ``text`` stays the instruction the run answers. A reading that still lacks a
    value (``missing``), or whose XDL does not parse back to its steps, is refused in the report.
    """

    text: str
    reading: Reading | None = None


class RunAccepted(Message, frozen=True, kw_only=True):
    """Reply of ``executive/rpc/run``: the run has started; watch ``event/progress`` for ``run_id``."""

    run_id: str


class RunProgress(Message, frozen=True, kw_only=True):
    """One phase of one step has started (or, for ``finish``, the run has ended)."""

    header: Header = Header()
    run_id: str
    step: int
    operator: str = ""
    phase: Phase
    elapsed_s: float
    detail: str = ""


class PourOutcome(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """What the pouring skill reported, in g: the target, what the scale gained, the error.

    ``spill_g`` is None when nothing measured it: the skill sees only the scale under the target;
    the sim's ground truth (``sim/state/contents``) is what measures a spill in tests and benchmarks.
    """

    target_g: float
    poured_g: float
    error_g: float
    spill_g: float | None = None


class StepReport(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """What happened in one procedure. ``planning_time_s`` sums every planning call of the step
    (rearrangements included); ``plan_attempts`` counts them."""

    index: int
    operator: str
    status: Literal["succeeded", "failed", "cancelled", "not_started"]
    decision: ReasonReply | None = None
    tool_changes: tuple[str, ...] = ()
    rearrangements: tuple[Rearrangement, ...] = ()
    planning_time_s: float = 0.0
    plan_attempts: int = 0
    pour: PourOutcome | None = None
    error: Error | None = None


class RunReport(Message, frozen=True, kw_only=True):
    """The whole run: the XDL, every decision, tool change, rearrangement, planning time and pour,
    and, where it failed, which step failed and why (``error.step``, ``failed_step``).

    ``summary``: the protocol that ran (or was to run) in plain words. ``clarification``: where the
    instruction was ambiguous or partly understood, the question and the readings to offer; send the
    chosen one back as ``RunRequest.reading``.
    """

    header: Header = Header()
    run_id: str
    text: str
    status: RunStatus
    xdl: str = ""
    summary: str = ""
    clarification: Clarification | None = None
    steps: tuple[StepReport, ...] = ()
    failed_step: int | None = None
    error: Error | None = None
    elapsed_s: float = 0.0
    moved: bool = False


class RunRef(Message, frozen=True, kw_only=True):
    """Names a run, for ``cancel`` and ``report``."""

    run_id: str


class CancelReply(Message, frozen=True, kw_only=True):
    run_id: str
    cancelled: bool
    detail: str = ""


RUN = Route("executive", "rpc", "run", RunRequest, RunAccepted, doc="start a workflow from one sentence",
            rate=RUN_RATE)
CANCEL = Route("executive", "rpc", "cancel", RunRef, CancelReply, doc="cancel a run; the arm stops")
REPORT = Route("executive", "rpc", "report", RunRef, RunReport, doc="the report of a run (so far)")
PROGRESS = Route("executive", "event", "progress", RunProgress, doc="phase started, per step")
FINAL = Route("executive", "event", "report", RunReport, doc="one per run, when it ends")

ROUTES: tuple[Route, ...] = (RUN, CANCEL, REPORT, PROGRESS, FINAL)
