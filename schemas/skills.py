"""Messages and routes of the skills service: every skill is an action.

Each ``skills/rpc/<skill>`` replies ``Accepted`` at once (``goal_id`` is the caller's request id,
so a caller can wait for the outcome before it even asks). ``SkillProgress`` events follow on
``skills/event/progress`` and exactly one ``SkillDone`` on ``skills/event/done``: ``ok`` with the
skill's figures, or ``error``. The arm does one skill at a time: a second goal while one runs is
refused (``invalid_request``, naming the running goal). ``skills/rpc/stop`` stops the arm and
the devices at once and ends the running goal with ``cancelled``.
"""

from __future__ import annotations

import msgspec

from schemas.base import Accepted, Error, Header, Message
from schemas.executive import PourOutcome
from schemas.keys import SKILL_RATE, Route
from schemas.planner import PlanReply


class ChangeTool(Message, frozen=True, kw_only=True):
    """Mount ``tool`` (two_finger, three_finger, suction): park the current one, couple the new one."""

    tool: str


class PourSpec(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """What a Transfer pours: ``target_g`` of ``reagent`` from ``source`` (holding
    ``source_volume_ml`` before the pour, per the lab notebook) into ``target`` on the scale."""

    target_g: float
    reagent: str
    source: str
    source_volume_ml: float
    target: str


class Execute(Message, frozen=True, kw_only=True):
    """Run a planned trajectory. Where it holds a Pour segment, pour ``pour`` closed-loop on the
    scale instead of the planned tilt (a plan that pours needs one)."""

    plan: PlanReply
    pour: PourSpec | None = None


class Executing(Message, frozen=True, kw_only=True):
    """An execute goal was accepted and runs ``plan`` (``skills/event/executing``), so that a viewer
    can draw the motion while it runs; its ``SkillDone`` ends it."""

    header: Header = Header()
    goal_id: str
    plan: PlanReply


class Dispense(Message, frozen=True, kw_only=True):
    """Add: dispense ``volume_ml`` of ``reagent`` into ``vessel`` (on the scale) to its mass."""

    vessel: str
    reagent: str
    volume_ml: float


class StirGoal(Message, frozen=True, kw_only=True):
    """Stir ``vessel`` (on the stirrer, stir bar in it) at ``rpm`` for ``time_s`` once at speed."""

    vessel: str
    rpm: float
    time_s: float


class HeatGoal(Message, frozen=True, kw_only=True):
    """Bring ``vessel`` (on the hotplate) to ``temp_c`` and hold it for ``time_s``."""

    vessel: str
    temp_c: float
    time_s: float


class CleanGoal(Message, frozen=True, kw_only=True):
    """Empty and rinse ``vessel`` in place."""

    vessel: str
    solvent: str | None = None


class StopRequest(Message, frozen=True, kw_only=True):
    reason: str = ""


class StopReply(Message, frozen=True, kw_only=True):
    stopped_goal: str | None


class SkillStatusRequest(Message, frozen=True, kw_only=True):
    pass


class SkillStatus(Message, frozen=True, kw_only=True):
    """What the skills service knows now: the mounted tool, the joints, the running goal."""

    header: Header = Header()
    mounted_tool: str | None
    q_rad: tuple[float, float, float, float, float, float]
    running_goal: str | None = None


class SkillProgress(Message, frozen=True, kw_only=True):
    header: Header = Header()
    goal_id: str
    skill: str
    fraction: float | None = None
    detail: str = ""


class SkillResult(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The figures a finished skill reports (those that apply to it)."""

    duration_s: float = 0.0
    mounted_tool: str | None = None
    max_tracking_error_rad: float | None = None
    pour: PourOutcome | None = None
    reached: float | None = None  # the rpm or °C reached, for stir and heat


class SkillDone(Message, frozen=True, kw_only=True):
    header: Header = Header()
    goal_id: str
    skill: str
    ok: bool
    result: SkillResult = SkillResult()
    error: Error | None = None


CHANGE_TOOL = Route("skills", "rpc", "change_tool", ChangeTool, Accepted, doc="tool change at the rack", rate=SKILL_RATE)
EXECUTE = Route("skills", "rpc", "execute", Execute, Accepted, doc="run a trajectory (and its pour)", rate=SKILL_RATE)
DISPENSE = Route("skills", "rpc", "dispense", Dispense, Accepted, doc="Add: dispense to mass", rate=SKILL_RATE)
STIR = Route("skills", "rpc", "stir", StirGoal, Accepted, doc="stir at rpm for a time", rate=SKILL_RATE)
HEAT = Route("skills", "rpc", "heat", HeatGoal, Accepted, doc="heat/chill to a setpoint and hold", rate=SKILL_RATE)
CLEAN = Route("skills", "rpc", "clean", CleanGoal, Accepted, doc="empty and rinse a vessel", rate=SKILL_RATE)
STOP = Route("skills", "rpc", "stop", StopRequest, StopReply, doc="stop the arm and devices now")
STATUS = Route("skills", "rpc", "status", SkillStatusRequest, SkillStatus, doc="mounted tool, joints, goal")
PROGRESS = Route("skills", "event", "progress", SkillProgress, doc="progress of the running goal")
DONE = Route("skills", "event", "done", SkillDone, doc="one per goal: its figures or its error")
EXECUTING = Route("skills", "event", "executing", Executing, doc="the plan of each accepted execute goal")

ROUTES: tuple[Route, ...] = (CHANGE_TOOL, EXECUTE, DISPENSE, STIR, HEAT, CLEAN, STOP, STATUS, PROGRESS, DONE,
                           EXECUTING)
