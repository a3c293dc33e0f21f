"""The executive's ports bound to the bus: each call is one typed rpc, each failure a PortError."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TypeVar

from schemas import llm, perception, planner, skills
from schemas.base import Error, Message
from schemas.executive import PourOutcome
from schemas.keys import Route
from schemas.llm import GenerateReply, InventoryItem, ReasonReply, ReasonRequest, ValidateReply
from schemas.perception import WorldState
from schemas.planner import FeasibilityReply, Goal, PlanReply, PlanRequest
from services.executive.ports import Joints, PortError
from services.runtime.abort import unabortable
from services.runtime.action import ActionClient
from services.runtime.bus import Bus, RpcError
from services.runtime.watch import AliveWatch

T = TypeVar("T")
log = logging.getLogger("autochem.executive")

GENERATE_TIMEOUT_S = 60.0
REASON_TIMEOUT_S = 10.0
GROUND_TIMEOUT_S = 20.0
PLAN_TIMEOUT_S = 120.0  # the planner's own budget is 60 s; this only catches a planner that hangs
FEASIBILITY_TIMEOUT_S = 90.0  # a test takes well under a second, but waits behind a plan in progress
TOOL_CHANGE_TIMEOUT_S = 180.0
DEVICE_MARGIN_S = 300.0  # on top of the requested stir/heat time: spin-up, heat-up, settling

# The vessel must stay within 5 deg of upright while it is carried; the plan keeps the grasped
# pose within this, leaving the rest for what the plan cannot see: the vessel settling in the
# fingers and the arm's tracking. Measured on the MuJoCo sim: a side-grasped beaker carried on a
# plan whose worst planned tilt stays under 5 deg tilted 5.65 deg (the end-to-end test's watch).
PLANNED_CARRY_TILT_DEG = 3.0


def to_plan_request(world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> PlanRequest:
    return PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=q_start, seed=seed,
                       max_tilt_deg=PLANNED_CARRY_TILT_DEG)


def _call(fn: Callable[[], T]) -> T:
    try:
        return fn()
    except RpcError as exc:
        raise PortError(exc.error) from None


class BusLanguage:
    def __init__(self, bus: Bus) -> None:
        self.bus = bus

    def generate(self, text: str, inventory: tuple[InventoryItem, ...]) -> GenerateReply:
        req = llm.GenerateRequest(text=text, inventory=inventory)
        reply: GenerateReply = _call(lambda: self.bus.call(llm.GENERATE, req, timeout_s=GENERATE_TIMEOUT_S))
        return reply

    def validate(self, xdl: str, inventory: tuple[InventoryItem, ...]) -> ValidateReply:
        req = llm.ValidateRequest(xdl=xdl, inventory=inventory)
        reply: ValidateReply = _call(lambda: self.bus.call(llm.VALIDATE, req, timeout_s=REASON_TIMEOUT_S))
        return reply

    def reason(self, request: ReasonRequest) -> ReasonReply:
        reply: ReasonReply = _call(lambda: self.bus.call(llm.REASON, request, timeout_s=REASON_TIMEOUT_S))
        return reply


class BusPerception:
    def __init__(self, bus: Bus) -> None:
        self.bus = bus

    def ground(self, targets: tuple[str, ...], required: tuple[str, ...], mounted_tool: str | None) -> WorldState:
        req = perception.WorldStateRequest(targets=targets, required=required, mounted_tool=mounted_tool)
        world: WorldState = _call(lambda: self.bus.call(perception.WORLD_STATE, req, timeout_s=GROUND_TIMEOUT_S))
        return world


class BusPlanner:
    """``to_request`` builds the planner's request from the executive's view (it owns the conversion
    between the World State that perception publishes and what the planner takes)."""

    def __init__(self, bus: Bus, to_request: Callable[[WorldState, Goal, str, Joints, int], Message]) -> None:
        self.bus = bus
        self.to_request = to_request

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> PlanReply:
        req = self.to_request(world, goal, tool, q_start, seed)
        reply: PlanReply = _call(lambda: self.bus.call(planner.PLAN, req, timeout_s=PLAN_TIMEOUT_S))
        return reply

    def feasibility(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> FeasibilityReply:
        req = self.to_request(world, goal, tool, q_start, seed)
        reply: FeasibilityReply = _call(lambda: self.bus.call(planner.FEASIBILITY, req, timeout_s=FEASIBILITY_TIMEOUT_S))
        return reply


class BusSkills:
    """With ``watch``, a skill in progress ends as ``unavailable`` the moment the skills service goes."""

    def __init__(self, bus: Bus, watch: AliveWatch | None = None) -> None:
        self.bus = bus
        self.actions = ActionClient(bus, skills.DONE, watch)

    def _status(self) -> skills.SkillStatus:
        st: skills.SkillStatus = _call(lambda: self.bus.call(skills.STATUS, skills.SkillStatusRequest(), timeout_s=5))
        return st

    def _run(self, route: Route, req: Message, timeout_s: float) -> skills.SkillDone:
        done: skills.SkillDone = _call(lambda: self.actions.run(route, req, timeout_s=timeout_s))
        if not done.ok:
            raise PortError(done.error or Error(code="execution_failed", service="skills",
                                                message=f"{route.rel}: failed without a reason"))
        return done

    def mounted_tool(self) -> str | None:
        return self._status().mounted_tool

    def joints(self) -> Joints:
        return self._status().q_rad

    def change_tool(self, tool: str) -> None:
        self._run(skills.CHANGE_TOOL, skills.ChangeTool(tool=tool), TOOL_CHANGE_TIMEOUT_S)

    def execute(self, plan: PlanReply, pour: skills.PourSpec | None) -> PourOutcome | None:
        duration = plan.points[-1].t_s if plan.points else 0.0
        req = skills.Execute(plan=plan, pour=pour)
        return self._run(skills.EXECUTE, req, duration + DEVICE_MARGIN_S).result.pour

    def add(self, vessel: str, reagent: str, volume_ml: float) -> None:
        self._run(skills.DISPENSE, skills.Dispense(vessel=vessel, reagent=reagent, volume_ml=volume_ml),
                  DEVICE_MARGIN_S)

    def stir(self, vessel: str, rpm: float, time_s: float) -> None:
        self._run(skills.STIR, skills.StirGoal(vessel=vessel, rpm=rpm, time_s=time_s), time_s + DEVICE_MARGIN_S)

    def heat(self, vessel: str, temp_c: float, time_s: float) -> None:
        self._run(skills.HEAT, skills.HeatGoal(vessel=vessel, temp_c=temp_c, time_s=time_s), time_s + DEVICE_MARGIN_S)

    def clean(self, vessel: str) -> None:
        self._run(skills.CLEAN, skills.CleanGoal(vessel=vessel), DEVICE_MARGIN_S)

    def stop(self) -> None:
        try:
            with unabortable():  # a cancelled run's own stop must still go out
                self.bus.call(skills.STOP, skills.StopRequest(reason="run cancelled"), timeout_s=5)
        except RpcError as exc:  # the report says "cancelled" either way; the log says why the stop failed
            log.error("could not stop the skills service: %s", exc)
