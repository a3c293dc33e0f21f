"""Tool changing: park, couple, verify, in the right order; refusals and failed couplings named."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from bench.pour_plant import PourPlant
from schemas.perception import WorldState
from schemas.planner import Goal, PlanReply, PlanStats, RackGoal, Segment, TrajectoryPoint
from schemas.sim import ToolState
from services.skills.ports import Joints, SkillError
from services.skills.toolchange import change_tool
from tests.skills.fakes import FakeLab


@dataclass
class FakeMotion:
    goals: list[str] = field(default_factory=list)

    def ground(self) -> WorldState:
        return WorldState(objects=(), equipment=(), mounted_tool=None, grid={})

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints) -> PlanReply:
        assert isinstance(goal, RackGoal)
        self.goals.append(f"{goal.action} {goal.tool} carrying {tool or 'nothing'}")
        pts = (TrajectoryPoint(t_s=0.0, q_rad=q_start), TrajectoryPoint(t_s=1.0, q_rad=q_start))
        return PlanReply(points=pts, segments=(Segment(operator="MoveFree", start=0, end=1),),
                         stats=PlanStats(attempts=1, planning_time_s=0.0, particles=1, steps=0,
                                         satisfied_particles=1, max_tilt_deg=0.0))


class RackLab(FakeLab):
    refuse_couple: bool = False

    def couple(self, tool: str) -> ToolState:
        self.calls.append(f"couple {tool}")
        if not self.refuse_couple:
            self.mounted = tool
        return self.tool_state()

    def release(self, tool: str) -> ToolState:
        self.calls.append(f"release {tool}")
        self.mounted = None
        return self.tool_state()


def test_change_parks_the_old_tool_then_couples_the_new_one() -> None:
    lab, motion = RackLab(PourPlant("water", seed=1), mounted="two_finger"), FakeMotion()
    steps = change_tool(lab, motion, "suction")
    assert steps == ["release two_finger", "couple suction"] and lab.mounted == "suction"
    assert motion.goals == ["dock two_finger carrying two_finger", "retreat two_finger carrying nothing",
                            "dock suction carrying nothing", "retreat suction carrying suction"]
    assert [c for c in lab.calls if not c.startswith("run")] == ["release two_finger", "couple suction"]
    assert change_tool(lab, motion, "suction") == []  # already mounted: nothing moves


def test_refusals_and_a_failed_coupling_are_named() -> None:
    lab, motion = RackLab(PourPlant("water", seed=1), mounted=None), FakeMotion()
    with pytest.raises(SkillError, match="unknown tool 'gripper'"):
        change_tool(lab, motion, "gripper")
    lab.held = "beaker_A"
    with pytest.raises(SkillError, match="while holding beaker_A"):
        change_tool(lab, motion, "three_finger")
    lab.held = None
    lab.refuse_couple = True
    with pytest.raises(SkillError, match="coupling three_finger failed: the sim reports a bare flange"):
        change_tool(lab, motion, "three_finger")
