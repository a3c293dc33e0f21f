"""Pose error between FK and a target pose."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class PoseError:
    """||p - p*||^2 + rot_weight * ||R - R*||_F^2 (m^2; the Frobenius term equals 4 (1 - cos angle)).

    T, T_target: (..., 4, 4) -> (...,).
    """

    name: str = "pose"
    weight: float = 1.0
    rot_weight: float = 0.05

    def __call__(self, T: Tensor, T_target: Tensor) -> Tensor:
        dp = T[..., :3, 3] - T_target[..., :3, 3]
        dR = T[..., :3, :3] - T_target[..., :3, :3]
        return self.weight * ((dp * dp).sum(-1) + self.rot_weight * (dR * dR).sum((-1, -2)))

    @staticmethod
    def residuals(T: Tensor, T_target: Tensor) -> tuple[Tensor, Tensor]:
        """(position error m, rotation error rad), each (...,)."""
        dp = (T[..., :3, 3] - T_target[..., :3, 3]).norm(dim=-1)
        tr = (T[..., :3, :3].transpose(-1, -2) @ T_target[..., :3, :3]).diagonal(dim1=-2, dim2=-1).sum(-1)
        return dp, torch.arccos(((tr - 1) / 2).clamp(-1.0, 1.0))
