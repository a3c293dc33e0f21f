"""Placement: stable on the support surface, and inside a target region (a grid cell)."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor


@dataclass(frozen=True)
class PlacementStability:
    """The object's base rests on the support's top face and its footprint lies on it.

    base_xyz: (..., 3) m centre of the object's bottom face; support_center: (..., 2) m xy of the
    support top; support_half: (..., 2) half extents of the top face (m); support_top_z: (...,) m;
    footprint_r: (...,) m the object's footprint radius.
    Cost (m^2): (z - top)^2 + sum_xy relu(|xy - c| + r - half)^2.
    """

    name: str = "stability"
    weight: float = 1.0

    def __call__(
        self, base_xyz: Tensor, support_center: Tensor, support_half: Tensor, support_top_z: Tensor, footprint_r: Tensor
    ) -> Tensor:
        dz = base_xyz[..., 2] - support_top_z
        over = ((base_xyz[..., :2] - support_center).abs() + footprint_r[..., None] - support_half).clamp_min(0)
        return self.weight * (dz * dz + (over * over).sum(-1))


@dataclass(frozen=True)
class PlacementRegion:
    """The placed object's xy lies inside a rectangle shrunk by ``margin_m``.

    xy: (..., 2) m; center: (..., 2); half: (..., 2) -> (...,) sum relu(|xy - c| - (half - margin))^2.
    """

    name: str = "region"
    weight: float = 1.0
    margin_m: float = 0.0

    def __call__(self, xy: Tensor, center: Tensor, half: Tensor) -> Tensor:
        over = ((xy - center).abs() - (half - self.margin_m)).clamp_min(0)
        return self.weight * (over * over).sum(-1)
