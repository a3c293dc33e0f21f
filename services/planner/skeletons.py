"""The one registry of operator skeletons: each goal type -> the blocks its plan is made of.

    pb = build_problem(scene, goal, tool, B, seed, dtype)
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from models import TOOL_NAMES
from schemas.planner import Goal, MoveGoal, ParkGoal, RackGoal, StirGoal, TransferGoal
from services.planner.problem import GRASP_MODE, Problem, build_move, build_stir, build_transfer
from services.planner.rack import build_park, build_rack
from services.planner.world import Scene

SKELETONS: dict[type, Callable[[Problem, Goal], None]] = {
    TransferGoal: build_transfer,  # type: ignore[dict-item]
    MoveGoal: build_move,  # type: ignore[dict-item]
    StirGoal: build_stir,  # type: ignore[dict-item]
    RackGoal: build_rack,  # type: ignore[dict-item]
    ParkGoal: build_park,  # type: ignore[dict-item]
}


def tools_for(goal: Goal) -> tuple[str, ...]:
    """The mounted tools a goal can be planned with ("" = bare flange)."""
    if isinstance(goal, RackGoal | ParkGoal):
        return ("", *TOOL_NAMES)
    return tuple(GRASP_MODE)


def build_problem(
    scene: Scene, goal: Goal, tool: str, B: int, seed: int, dtype: torch.dtype, device: torch.device | str = "cpu"
) -> Problem:
    """Sample B particles' parameters and the keyframe program for a goal. Raises ValueError for a
    goal type with no skeleton or a tool the goal cannot be planned with."""
    if type(goal) not in SKELETONS:
        raise ValueError(f"no skeleton for {type(goal).__name__}; skeletons: {', '.join(t.__name__ for t in SKELETONS)}")
    if tool not in tools_for(goal):
        raise ValueError(f"unknown tool {tool!r} for {type(goal).__name__}; tools: {', '.join(map(repr, tools_for(goal)))}")
    pb = Problem(
        B=B,
        dtype=dtype,
        generator=torch.Generator().manual_seed(seed),
        world=scene,
        tool=tool,
        device=torch.device(device),
    )
    SKELETONS[type(goal)](pb, goal)
    return pb
