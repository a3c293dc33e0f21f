"""Cost terms of the batched planner, one small unit each, and the one registry of them.

from services.planner.costs import make_cost
pose = make_cost("pose", weight=10.0)
"""

from __future__ import annotations

from typing import Any

from services.planner.costs.collision import HeldObjectWorld, SelfCollision, WorldCollision
from services.planner.costs.limits import JointLimitMargin, JointLimits
from services.planner.costs.path import PathLength
from services.planner.costs.placement import PlacementRegion, PlacementStability
from services.planner.costs.pose import PoseError
from services.planner.costs.upright import Upright, upright_threshold

COSTS: dict[str, type] = {
    "pose": PoseError,
    "joint_limits": JointLimits,
    "self_collision": SelfCollision,
    "robot_world": WorldCollision,
    "held_world": HeldObjectWorld,
    "upright": Upright,
    "stability": PlacementStability,
    "region": PlacementRegion,
    "path_length": PathLength,
    "joint_margin": JointLimitMargin,
}


def make_cost(name: str, **cfg: Any) -> Any:
    """Instantiate a cost term by name. Raises ValueError listing the valid names."""
    if name not in COSTS:
        raise ValueError(f"unknown cost {name!r}; costs: {', '.join(sorted(COSTS))}")
    return COSTS[name](**cfg)


__all__ = ["COSTS", "make_cost", "upright_threshold"]
