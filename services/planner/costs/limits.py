"""Joint limits (hard) and joint-limit margin (soft)."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor


@dataclass(frozen=True)
class JointLimits:
    """sum_j relu(q_j - hi_j)^2 + relu(lo_j - q_j)^2 (rad^2). q: (..., 6), lo/hi: (6,) -> (...,)."""

    name: str = "joint_limits"
    weight: float = 1.0

    def __call__(self, q: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
        return self.weight * ((q - upper).clamp_min(0) ** 2 + (lower - q).clamp_min(0) ** 2).sum(-1)


@dataclass(frozen=True)
class JointLimitMargin:
    """Soft: penalise joints closer than ``margin_rad`` to a limit, (margin - gap)^2 summed."""

    name: str = "joint_margin"
    weight: float = 1.0
    margin_rad: float = 0.1

    def __call__(self, q: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
        lo_gap = q - lower
        hi_gap = upper - q
        m = self.margin_rad
        return self.weight * ((m - lo_gap).clamp_min(0) ** 2 + (m - hi_gap).clamp_min(0) ** 2).sum(-1)
