"""Where a failed attempt's closest particle collides, in words for the planner's error message.

The constraint counts say *what* no particle satisfied ("robot_world (0 particles satisfied it)");
this says *where*: of the particle with the least summed violation, the deepest contact of the arm,
the tool or the held object with an obstacle, its depth (the obstacle's collision margin counted)
and the operator during which it happens, for example
"the tool reaches 12.6 mm into stirrer during SidePick of beaker_A". A user (or the executive) can
then see what is in the way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from services.planner.evaluator import Evaluator, dynamic_world
from services.planner.geometry import G_HELD, GROUP_NAMES
from services.planner.problem import select

if TYPE_CHECKING:
    from services.planner.optimizer import Result
    from services.planner.world import WorldTensors


@dataclass(frozen=True)
class Contact:
    """The deepest contact of a particle: ``depth_m`` > 0 into ``obstacle`` (a World State object or
    equipment id, or the table), by ``part`` of the arm, tool or held object, during ``where``."""

    depth_m: float
    part: str
    obstacle: str
    where: str

    def describe(self) -> str:
        return f"the {self.part} reaches {self.depth_m * 1000:.1f} mm into {self.obstacle} during {self.where}"


def worst_contact(ev: Evaluator, res: Result) -> Contact | None:
    """The deepest contact of ``res``'s least-violating particle, or None when it touches nothing."""
    with torch.no_grad():
        _, viol = ev.evaluate(res.P, res.Q, res.V, ev.cfg.samples_per_piece)
        over = torch.stack([v.clamp_min(0) for v in viol.values()]).sum(0)
        b = int(over.argmin())
        P = select(res.P, torch.tensor([b], device=res.Q.device))
        sol = ev.solid_mask
        rad, floor_rad = ev.robot.radii[sol], ev.robot.floor_radii[sol]
        groups = ev.robot.spheres.group[sol]
        deepest: tuple[float, Contact | None] = (0.0, None)
        for s in ev.pb.segments:
            X = ev.path(s, res.Q[b : b + 1], res.V[b : b + 1], ev.cfg.dense_samples)
            F = ev.robot.frames(X)
            C = ev.robot.centers(F)[0][:, sol]  # (n, S, 3)
            worlds = [w for w in (ev.static, dynamic_world(s.dynamic, P, X.dtype)) if w is not None]
            where = f"{s.operator} of {s.object_id}" if s.object_id else s.operator
            for w in worlds:
                deepest = min(deepest, _deepest(C, rad, floor_rad, groups, w, where), key=lambda d: d[0])
            if s.held is not None:
                T_obj = F[0, :, 7] @ s.held.T_tcp_obj(P)[0]  # (n, 4, 4)
                H = (T_obj[:, None, :3, :3] @ s.held.sphere_centers[None, :, :, None])[..., 0] + T_obj[:, None, :3, 3]
                hr = s.held.sphere_radii
                hg = torch.full((H.shape[1],), G_HELD, device=H.device)
                for w in worlds:
                    # the held object rests on its support at the ends of a carry: touching is no contact
                    deepest = min(deepest, _deepest(H, hr, hr, hg, w, where, slack_m=1e-3), key=lambda d: d[0])
    depth, contact = deepest
    return contact if depth < 0 else None


def _deepest(C: Tensor, rad: Tensor, floor_rad: Tensor, groups: Tensor, w: WorldTensors, where: str,
             slack_m: float = 0.0) -> tuple[float, Contact]:
    """(most negative clearance m, its contact) of spheres C (n, S, 3) against obstacles w."""
    d = w.signed_distance(C[None])[0] - rad[None, :, None]  # (n, S, O), the table first when w has it
    if w.floor_z is not None:
        d[..., 0] = C[..., 2] - w.floor_z - floor_rad[None]
    d = d + slack_m
    m = d.amin(0)  # (S, O)
    flat = int(m.argmin())
    i, o = divmod(flat, m.shape[1])
    depth = float(m[i, o])
    part = GROUP_NAMES[int(groups[i])].replace("_", " ")
    obstacle = w.names[o] if o < len(w.names) else f"obstacle {o}"
    return depth, Contact(depth_m=-depth, part=part, obstacle=obstacle, where=where)
