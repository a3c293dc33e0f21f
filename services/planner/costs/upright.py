"""The upright cost J_up = 1 - u_o . z_w of a held vessel (paper eq. 7-9)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from torch import Tensor


def upright_threshold(max_tilt_deg: float = 5.0) -> float:
    """J_up bound for a maximum tilt: 1 - cos(theta_max)."""
    return 1.0 - math.cos(math.radians(max_tilt_deg))


@dataclass(frozen=True)
class Upright:
    """J_up = 1 - u_o . z_w with u_o(q) = R_tcp(q) u_tcp, where u_tcp = R_grasp^-1 z_w is the
    vessel's axis in the TCP frame, fixed at grasp time (paper eq. 7-8).

    R_tcp: (..., 3, 3), u_tcp: (..., 3) unit. Returns (...,): J_up itself when ``hinge`` is False,
    else relu(J_up - (1 - cos max_tilt))^2, zero inside the allowed cone (eq. 9).
    """

    name: str = "upright"
    weight: float = 1.0
    max_tilt_deg: float = 5.0
    hinge: bool = True

    def j_up(self, R_tcp: Tensor, u_tcp: Tensor) -> Tensor:
        u = (R_tcp @ u_tcp[..., None])[..., 0]
        return 1.0 - u[..., 2]

    def __call__(self, R_tcp: Tensor, u_tcp: Tensor) -> Tensor:
        j = self.j_up(R_tcp, u_tcp)
        if not self.hinge:
            return self.weight * j
        return self.weight * (j - upright_threshold(self.max_tilt_deg)).clamp_min(0) ** 2
