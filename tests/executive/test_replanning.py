"""Rearrangement decided by what the planner can do, with the real reasoner and planner on the
kinematic dry run: a neighbour moved because the feasibility test names it, and one moved because a
failed plan reached into it."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import msgspec
import pytest
import torch

from models import load_layout
from schemas.base import Error
from schemas.executive import RunProgress
from schemas.llm import GenerateReply, InventoryItem, ReasonReply, ReasonRequest, ValidateReply
from schemas.perception import ObjectState, WorldState
from schemas.planner import FeasibilityReply, Goal, MoveGoal, TransferGoal
from services.executive.dryrun import DryRunLab, InProcessLanguage, InProcessPlanner
from services.executive.notebook import Notebook
from services.executive.ports import Joints, PortError
from services.executive.steps import refuse_fixed
from services.executive.workflow import Workflow
from services.planner.optimizer import OptimizerCfg
from services.planner.scenes import START_CONFIGS, labware_object, random_scene, world_state


@dataclass
class FailureOnlyLanguage:
    """The real generator, validator and reasoner, with the reasoner's footprint rearrangements withheld:
    only a failed plan can show what is in the way."""

    inner: InProcessLanguage = field(default_factory=InProcessLanguage)
    withheld: list[str] = field(default_factory=list)

    def generate(self, text: str, inventory: tuple[InventoryItem, ...]) -> GenerateReply:
        return self.inner.generate(text, inventory)

    def validate(self, xdl: str, inventory: tuple[InventoryItem, ...]) -> ValidateReply:
        return self.inner.validate(xdl, inventory)

    def reason(self, request: ReasonRequest) -> ReasonReply:
        reply = self.inner.reason(request)
        keep = tuple(r for r in reply.rearrangements if r.cause != "geometry")
        self.withheld += [r.object_id for r in reply.rearrangements if r.cause == "geometry"]
        return msgspec.structs.replace(reply, rearrange=bool(keep), rearrangements=keep)


def standing(oid: str, cell: str) -> ObjectState:
    lay = load_layout()
    x, y = lay.grid.centre(cell)
    return labware_object(oid, x, y, lay.yaw_facing_cameras(x, y), False)


@dataclass
class PlanOnlyPlanner(InProcessPlanner):
    """The real planner without its feasibility test (as a planner that cannot run it): only a failed
    plan can show what is in the way."""

    def feasibility(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> FeasibilityReply:
        raise PortError(Error(code="unavailable", service="planner", message="feasibility is not asked here"))


def hemmed_in() -> tuple[DryRunLab, Notebook]:
    """beaker_A in G10, hemmed in by three bottles; flask_B waits on the scale."""
    objects = (standing("beaker_A", "G10"), standing("flask_B", "G5"), standing("bottle_A", "G6"),
               standing("bottle_B", "G9"), standing("bottle_C", "G11"))
    inventory = tuple(InventoryItem(id=o.id, kind=o.kind, volume_ml=50.0 if o.id == "beaker_A" else 0.0,
                                    reagent="water" if o.id == "beaker_A" else None) for o in objects)
    return DryRunLab(world_state(objects, "two_finger"), START_CONFIGS["park"], tool="two_finger"), Notebook(inventory)


# steps, not the clock, bound each attempt, so a busy machine changes the time and not the outcome
BOUNDED = {"particles": 64, "time_budget_s": 300.0, "cfg": replace(OptimizerCfg(), max_steps=60)}


@pytest.mark.timeout(900)
def test_a_grasp_that_needs_a_neighbour_moved_first_is_solved_by_moving_it_before_any_plan() -> None:
    # Table 4's Transfer seed 21: no side grasp of beaker_A clears flask_D in G11 (bench/grasp_grid.py
    # finds none on a 2400-point grid), so the planner alone cannot do it; the executive can
    torch.set_num_threads(1)
    world, goal, _ = random_scene("transfer", 21)
    assert isinstance(goal, TransferGoal)
    inventory = tuple(InventoryItem(id=o.id, kind=o.kind, volume_ml=50.0 if o.id == goal.from_vessel else 0.0,
                                    reagent="water" if o.id == goal.from_vessel else None) for o in world.objects)
    lab = DryRunLab(world, START_CONFIGS["park"], tool=world.mounted_tool)
    planner = InProcessPlanner(**BOUNDED)  # type: ignore[arg-type]
    events: list[RunProgress] = []
    wf = Workflow("feasible", language=InProcessLanguage(), perception=lab, planner=planner, skills=lab,
                  lab=Notebook(inventory), progress=events.append)
    report = wf.run(f"transfer 5 mL from {goal.from_vessel} to {goal.to_vessel}")
    assert report.status == "succeeded", report.error
    cleared = [r for r in report.steps[0].rearrangements if r.cause == "feasibility"]
    assert [r.object_id for r in cleared] == ["flask_D"]
    assert cleared[0].reason == "the planner finds no clear keyframes for Transfer with flask_D in G11"
    assert lab.cell_of("flask_D") == cleared[0].target_cell
    said = [e.detail for e in events if e.phase == "feasibility"]
    assert any(d.startswith("pick of beaker_A: none of") and "with flask_D where it stands" in d for d in said)
    # flask_D was moved before the Transfer was planned at all, and the Transfer then planned at once
    goals = [(c["goal"], c["code"]) for c in planner.call_log() if c["goal"] != "ParkGoal"]
    transfers = [g for g in goals if g[0] == "TransferGoal"]
    assert transfers == [("TransferGoal", "")]
    assert goals.index(("TransferGoal", "")) > 0 and goals[goals.index(("TransferGoal", "")) - 1] == ("MoveGoal", "")


@pytest.mark.timeout(900)  # about a minute alone; three plans of up to four attempts each under load
def test_a_transfer_whose_plan_fails_into_a_neighbour_is_solved_by_moving_it() -> None:
    torch.set_num_threads(1)
    lab, notebook = hemmed_in()
    planner = PlanOnlyPlanner(**BOUNDED)  # type: ignore[arg-type]
    language = FailureOnlyLanguage()
    wf = Workflow("replan", language=language, perception=lab, planner=planner, skills=lab,
                  lab=notebook, progress=lambda p: None)
    report = wf.run("transfer 5 mL from beaker_A to flask_B")
    assert report.status == "succeeded", report.error
    (moved,) = report.steps[0].rearrangements
    assert (moved.object_id, moved.cause) == ("bottle_C", "plan_failure")
    assert "failed reaching into bottle_C" in moved.reason
    assert lab.cell_of("bottle_C") == moved.target_cell
    # the Transfer failed (naming bottle_C), bottle_C was moved, then the Transfer was planned
    calls = [(c["goal"], c["code"]) for c in planner.call_log() if c["goal"] != "ParkGoal"]
    assert calls[0][0] == "TransferGoal" and calls[0][1] in ("planning_failed", "timeout")
    assert calls[1:] == [("MoveGoal", ""), ("TransferGoal", "")]
    assert "bottle_C" not in language.withheld  # the footprint test did not flag it: only the failure did


def test_a_pick_only_a_tool_in_the_rack_closes_is_refused_naming_that_tool() -> None:
    # the real feasibility test on beaker_A beside the hanging suction tool, through the executive's refusal
    beaker = labware_object("beaker_A", 0.14, 0.45, 0.0, True)
    planner = InProcessPlanner()
    feas = planner.feasibility(world_state((beaker,), None), MoveGoal(object_id="beaker_A", cell="G1"),
                               "three_finger", START_CONFIGS["park"], 0)
    with pytest.raises(PortError) as e:
        refuse_fixed(feas, "Move")
    err = e.value.error
    assert (err.code, err.object_id) == ("infeasible", "suction@rack")
    assert err.message.startswith("Move is refused: the pick of beaker_A has no clear keyframes in 2048 draws with "
                                  "the suction tool hanging in the rack where it stands")
