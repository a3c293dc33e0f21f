"""The robot as the planner sees it: kinematics + sphere model (+ held object) + self-collision pairs."""

from __future__ import annotations

import functools

import torch
from torch import Tensor

from services.planner.costs.broadphase import PairClusters, cluster_pairs
from services.planner.geometry import (
    G_GRIP,
    G_TIP,
    Spheres,
    arm_spheres,
    frames_from_links,
    self_collision_pairs,
    sphere_centers,
    tool_spheres,
)
from services.planner.kinematics import ArmKinematics


def structural_contacts(kin: ArmKinematics, spheres: Spheres, n: int = 2000, seed: int = 0) -> Tensor:
    """(N, N) bool: pairs that overlap in every one of ``n`` random configurations (seeded).

    Such pairs touch by construction (e.g. wrist 1 and wrist 3 around the short wrist links), so
    checking them would flag every configuration.
    """
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, 6, generator=g, dtype=kin.dtype).to(kin.device)
    q = kin.lower + u * (kin.upper - kin.lower)
    frames = frames_from_links(kin.link_poses(q), kin.offsets[6], kin.T_flange_tcp)
    c = sphere_centers(frames, spheres)
    d = torch.cdist(c, c) - (spheres.radius[:, None] + spheres.radius[None, :])
    return (d < 0).all(0)


class RobotModel:
    """Arm + mounted tool ("" = bare flange): FK with the TCP, the sphere model and its
    self-collision pairs, all on ``device``.

    ``spheres`` are the arm's and the tool's spheres; ``pairs`` (M, 2) index into them. A held
    object's spheres are attached per motion by the optimiser (they depend on the sampled grasp).
    """

    def __init__(self, tool: str, dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu") -> None:
        self.tool = tool
        self.device = torch.device(device)
        self.kin = ArmKinematics.for_tool(tool or None, dtype=dtype, device=self.device)
        self.spheres = arm_spheres(dtype).cat(tool_spheres(tool, dtype)).to(dtype, self.device)
        self.pairs = self_collision_pairs(self.spheres, structural_contacts(self.kin, self.spheres))
        sp = self.spheres
        self.clusters: PairClusters = cluster_pairs(sp.frame, sp.center, sp.radius, self.pairs)
        g = self.spheres.group
        # (N,) m: the radii that count against the table top. The grip spheres do not (their finger
        # corner points, ``G_TIP``, stand in for them there; see ``geometry``).
        self.floor_radii = torch.where(g == G_GRIP, -1.0, self.spheres.radius)
        # (N,) bool: the spheres and points of the tool's gripping part
        self.grip_mask = (g == G_GRIP) | (g == G_TIP)

    @staticmethod
    @functools.lru_cache(maxsize=16)
    def shared(tool: str, device: str = "cpu") -> RobotModel:
        """The one float32 model per (tool, device), built once per process (building it tests
        2,000 random configurations for the structural contacts: about 0.1 s, which a plan paid
        every time). Callers must not change it."""
        return RobotModel(tool, device=device)

    def frames(self, q: Tensor) -> Tensor:
        """link1..6, flange, TCP poses in the base frame. q: (..., 6) rad -> (..., 8, 4, 4)."""
        return frames_from_links(self.kin.link_poses(q), self.kin.offsets[6], self.kin.T_flange_tcp)

    def centers(self, frames: Tensor) -> Tensor:
        """Sphere centres (..., N, 3) m in the base frame. frames: (..., 8, 4, 4)."""
        return sphere_centers(frames, self.spheres)

    @property
    def radii(self) -> Tensor:
        """(N,) m, inflated."""
        return self.spheres.radius

