"""Soft path length over a sequence of configurations."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor


@dataclass(frozen=True)
class PathLength:
    """sum_k ||q_{k+1} - q_k||^2 (rad^2). q: (..., K, 6) -> (...,)."""

    name: str = "path_length"
    weight: float = 1.0

    def __call__(self, q: Tensor) -> Tensor:
        d = q[..., 1:, :] - q[..., :-1, :]
        return self.weight * (d * d).sum((-1, -2))
