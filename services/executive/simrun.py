"""Algorithm 1 in one process on the MuJoCo sim: the executive's ports over a ``SteppedLab``.

    lab = SteppedLab(calibration=tmp / "calib.json", plan=scene_plan)
    report = sim_workflow("t0", lab, InProcessLanguage()).run("move bottle_A to G4, then ...")
    lab.watch.max_carry_tilt_deg, lab.sim.contents()      # the sim's ground truth afterwards

Everything between the sentence and the physics is the running system's code, called in-process
instead of over the bus: the llm core, perception's core on rendered frames, the planner at the
executive's carry bound (``adapters.to_plan_request``), and the skills (tool changes at the rack,
monitored trajectories, the closed-loop pour, the device skills) over the stepped sim. What is
left out is the transport: messages are not serialised, and sim time stops while a service thinks
(in the running system it goes on at the real-time factor).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from schemas.executive import PourOutcome, RunProgress
from schemas.perception import WorldState, WorldStateRequest
from schemas.planner import PlanReply
from schemas.skills import PourSpec
from services.executive.adapters import PLANNED_CARRY_TILT_DEG
from services.executive.dryrun import InProcessLanguage, InProcessPlanner
from services.executive.notebook import Notebook
from services.executive.ports import Joints, PortError
from services.executive.workflow import Workflow
from services.skills import devices
from services.skills.execution import execute_plan
from services.skills.lab_stepped import SteppedLab
from services.skills.ports import SkillError
from services.skills.toolchange import change_tool

T = TypeVar("T")


def _skill(fn: Callable[[], T]) -> T:
    try:
        return fn()
    except SkillError as exc:
        raise PortError(exc.error) from None


class SimPerception:
    """The Perception port: perception's core on a frame pair the stepped sim renders now."""

    def __init__(self, lab: SteppedLab) -> None:
        self.lab = lab

    def ground(self, targets: tuple[str, ...], required: tuple[str, ...], mounted_tool: str | None) -> WorldState:
        return _skill(lambda: self.lab.world_state(WorldStateRequest(targets=targets, required=required,
                                                                     mounted_tool=mounted_tool)))


class SimSkills:
    """The Skills port: the skills core (as ``services/skills/service.py`` binds it) over the stepped sim."""

    def __init__(self, lab: SteppedLab) -> None:
        self.lab = lab

    def mounted_tool(self) -> str | None:
        return _skill(lambda: self.lab.tool_state().mounted)

    def joints(self) -> Joints:
        return _skill(self.lab.joints)

    def change_tool(self, tool: str) -> None:
        _skill(lambda: change_tool(self.lab, self.lab, tool))

    def execute(self, plan: PlanReply, pour: PourSpec | None) -> PourOutcome | None:
        return _skill(lambda: execute_plan(self.lab, self.lab, self.lab, plan, pour))

    def add(self, vessel: str, reagent: str, volume_ml: float) -> None:
        _skill(lambda: devices.dispense(self.lab, self.lab, self.lab, vessel, reagent, volume_ml))

    def stir(self, vessel: str, rpm: float, time_s: float) -> None:
        _skill(lambda: devices.stir(self.lab, self.lab, vessel, rpm, time_s))

    def heat(self, vessel: str, temp_c: float, time_s: float) -> None:
        _skill(lambda: devices.heat(self.lab, self.lab, self.lab, vessel, temp_c, time_s))

    def clean(self, vessel: str) -> None:
        _skill(lambda: self.lab.drain(vessel))

    def stop(self) -> None:
        for off in (self.lab.stop, self.lab.stop_dispense, lambda: self.lab.hotplate(None, 0.0)):
            _skill(off)


def sim_workflow(run_id: str, lab: SteppedLab, language: InProcessLanguage, planner: InProcessPlanner | None = None,
                 progress: Callable[[RunProgress], None] = lambda p: None) -> Workflow:
    """A Workflow over ``lab``: the notebook from the sim's declared inventory (as the running
    executive loads it from ``sim/rpc/manifest``), the planner at the executive's carry bound."""
    planner = planner or InProcessPlanner(max_tilt_deg=PLANNED_CARRY_TILT_DEG)
    return Workflow(run_id, language=language, perception=SimPerception(lab), planner=planner,
                    skills=SimSkills(lab), lab=Notebook(lab.sim.manifest().items), progress=progress)
