"""``Evaluator``: the costs and constraint violations of a batch of particles on a planning problem.

A particle is the skeleton's continuous parameters P, its keyframe configurations Q (B, K, 6) and
its via configurations V (B, S, 6). The optimiser (``optimizer.py``) and the seeding of its pool
(``seeding.py``) both evaluate particles through it; ``CONSTRAINTS`` names the constraints a
particle must meet.
"""

from __future__ import annotations

import logging
import math

import torch
from torch import Tensor

from services.planner.costs import make_cost, upright_threshold
from services.planner.geometry import G_TIP, G_WRIST1, G_WRIST3, INFLATE_M
from services.planner.ik import ik_all
from services.planner.optimizer_cfg import OptimizerCfg
from services.planner.problem import Dynamic, Params, Problem, SegmentSpec, batch_of
from services.planner.robot import RobotModel
from services.planner.world import WorldTensors

CONSTRAINTS = ("ik", "joint_limits", "self_collision", "robot_world", "held_world", "upright", "region", "stability")
log = logging.getLogger("autochem.planner")


def dynamic_world(dyn: list[Dynamic], P: Params, dtype: torch.dtype) -> WorldTensors | None:
    """The moved objects at their per-particle poses, as obstacles with batched poses (B, 1, O, 4, 4)."""
    if not dyn:
        return None
    boxes = [d for d in dyn if d.obj.primitive == "box"]
    cyls = [d for d in dyn if d.obj.primitive == "cylinder"]

    def stackT(ds: list[Dynamic]) -> Tensor:
        return torch.stack([d.T_base_obj(P) for d in ds], 1)[:, None]

    B = batch_of(P)
    dev = next(iter(P.values())).device
    return WorldTensors(
        names=[d.obj.id for d in boxes + cyls],
        floor_z=None,
        box_T=stackT(boxes) if boxes else torch.zeros(B, 1, 0, 4, 4, dtype=dtype, device=dev),
        box_half=torch.tensor([d.obj.size_m for d in boxes], dtype=dtype, device=dev).reshape(-1, 3) / 2,
        cyl_T=stackT(cyls) if cyls else torch.zeros(B, 1, 0, 4, 4, dtype=dtype, device=dev),
        cyl_radius=torch.tensor([d.obj.radius_m for d in cyls], dtype=dtype, device=dev),
        cyl_height=torch.tensor([d.obj.height_m for d in cyls], dtype=dtype, device=dev),
    )


class Evaluator:
    """Costs and constraint violations of particles on a problem."""

    def __init__(self, pb: Problem, robot: RobotModel, static: WorldTensors, q_start: Tensor, cfg: OptimizerCfg):
        self.pb, self.robot, self.static, self.cfg = pb, robot, static, cfg
        self.q_start = q_start.to(dtype=pb.dtype, device=pb.device)
        self.kin = robot.kin
        self.via_index: list[int] = []
        n = 0
        for s in pb.segments:
            self.via_index.append(n)
            n += s.n_via
        self.n_via = n
        self.thr = upright_threshold(cfg.max_tilt_deg)
        self.c = {name: make_cost(name) for name in cfg.weights}
        self.arm_mask = robot.spheres.group <= G_WRIST1
        self.rigid_mask = ~robot.grip_mask
        self.tip_mask = robot.spheres.group == G_TIP
        self.solid_mask = ~self.tip_mask
        self.arm_only_mask = robot.spheres.group <= G_WRIST3
        # The start is given. Where it already reaches into the robot's own margin of the static world
        # (the spheres' INFLATE_M; an arm left at the edge of the table's margin by the last Place, its
        # joints a hair off the plan's end), every motion out of it starts inside that margin and no
        # particle could satisfy robot-world (seen as rack moves failing on the sim, "wrist3 reaches
        # 0.1 mm into table"). That depth, up to the margin, is allowed for this problem; the exact
        # shapes stay out of bounds (the final fcl check uses them).
        with torch.no_grad():
            _, w0 = self.static_terms(robot.centers(robot.frames(self.q_start))[None])
        depth = float(w0[0])
        self.start_allowance_m = depth + 1e-4 if 0.0 < depth <= INFLATE_M else 0.0
        if self.start_allowance_m:
            log.info("the start configuration reaches %.1f mm into the robot's margin: allowed", depth * 1000)

    def targets(self, P: Params) -> Tensor:
        """(B, K, 4, 4) T_base_tcp of every keyframe."""
        return torch.stack([fn(P) for _, fn in self.pb.keyframes], 1)

    def knots(self, s: SegmentSpec, Q: Tensor, V: Tensor) -> Tensor:
        """(B, 2 + n_via, 6): the segment's start, vias, end."""
        B = Q.shape[0]
        qa = self.q_start.expand(B, 6) if s.start == 0 else Q[:, s.start - 1]
        i = self.via_index[self.pb.segments.index(s)]
        return torch.cat([qa[:, None], V[:, i : i + s.n_via], Q[:, s.end - 1][:, None]], 1)

    def path(self, s: SegmentSpec, Q: Tensor, V: Tensor, m: int, shift: float = 0.0) -> Tensor:
        """(B, 1 + m * pieces, 6) joint-linear samples of the segment, ends included. Short
        motions without a via (approach, lift, descent, retreat) get a third of the samples.
        ``shift`` in [0, 1) moves the interior samples by that fraction of their spacing: the
        optimiser draws it anew every step, so over the steps the costs see the whole path."""
        k = self.knots(s, Q, V)
        if s.n_via == 0:
            m = max(1, m // 3)
        t = (torch.arange(1, m + 1, dtype=Q.dtype, device=Q.device) - shift) / m
        pieces = k[:, :-1, None] + (k[:, 1:, None] - k[:, :-1, None]) * t[None, None, :, None]
        return torch.cat([k[:, :1], pieces.flatten(1, 2)], 1)

    def static_terms(self, C: Tensor) -> tuple[Tensor, Tensor]:
        """Robot-world (cost (B,), worst violation (B,)) of robot sphere centres C (B, ..., N, 3)
        against the static world. The finger corner points meet the table top only (the grip
        spheres stand in for them elsewhere)."""
        r, rw, sol, tip = self.robot, self.c["robot_world"], self.solid_mask, self.tip_mask
        cost, worst = rw.terms(C[..., sol, :], r.radii[sol], self.static, r.floor_radii[sol])
        if self.static.floor_z is not None and tip.any():
            c1, w1 = rw.floor_terms(C[..., tip, :], r.radii[tip], self.static.floor_z)
            cost, worst = cost + c1, torch.maximum(worst, w1)
        return cost, worst

    def floor_clear(self, C: Tensor) -> Tensor:
        """(B,) bool: the table-top part of ``static_terms`` holds for sphere centres C (B, ..., N, 3):
        the cheap test to screen configurations with before the objects' distances."""
        r, rw, sol, tip = self.robot, self.c["robot_world"], self.solid_mask, self.tip_mask
        z = self.static.floor_z
        if z is None:
            return torch.ones(C.shape[0], dtype=torch.bool, device=C.device)
        ok = rw.floor_terms(C[..., sol, :], r.floor_radii[sol], z)[1] <= 0
        if tip.any():
            ok &= rw.floor_terms(C[..., tip, :], r.radii[tip], z)[1] <= 0
        return ok

    def segment_terms(
        self, s: SegmentSpec, X: Tensor, P: Params, frames: Tensor | None = None
    ) -> dict[str, tuple[Tensor, Tensor]]:
        """Per segment: name -> (cost (B,), worst violation (B,)) for the path X (B, n, 6);
        ``frames`` (B, n, 8, 4, 4) may be passed when already computed."""
        r = self.robot
        if frames is None:
            frames = r.frames(X)
        C = r.centers(frames)
        rad = r.radii
        dyn = dynamic_world(s.dynamic, P, X.dtype)
        out: dict[str, tuple[Tensor, Tensor]] = {}
        rw = self.c["robot_world"]
        sol = self.solid_mask
        Cs, rs = C[..., sol, :], rad[sol]
        cost, worst = self.static_terms(C)
        if dyn is not None:
            c2, w2 = rw.dense_terms(Cs, rs, dyn)
            cost, worst = cost + c2, torch.maximum(worst, w2)
        reach = dynamic_world(s.reach, P, X.dtype)
        if reach is not None:  # the gripping part may reach around these; the rest keeps clear
            keep = self.arm_only_mask if s.reach_tool else self.rigid_mask
            c3, w3 = rw.dense_terms(C[..., keep, :], rad[keep], reach)
            cost, worst = cost + c3, torch.maximum(worst, w3)
        out["robot_world"] = (cost, worst - self.start_allowance_m)
        out["self_collision"] = self.c["self_collision"].clustered_terms(C, rad, r.clusters)
        if s.held is not None:
            Tto = s.held.T_tcp_obj(P)  # (B, 4, 4)
            T_obj = frames[..., 7, :, :] @ Tto[:, None]
            hrad, loc = s.held.sphere_radii, s.held.sphere_centers
            nh = loc.shape[0]
            H = (T_obj[..., None, :3, :3] * loc[:, None, :]).sum(-1) + T_obj[..., None, :3, 3]  # (B, n, nh, 3)
            # the rim gap of an axis-sphere model of a cylinder: (sqrt(2) - 1) r
            hw = make_cost("held_world", cyl_margin_m=(math.sqrt(2) - 1) * float(hrad.max()))
            cost, worst = hw.terms(H, hrad, self.static)
            if dyn is not None:
                c2, w2 = hw.dense_terms(H, hrad, dyn)
                cost, worst = cost + c2, torch.maximum(worst, w2)
            out["held_world"] = (cost, worst)
            # the held object against the arm bodies it does not hang from
            both = torch.cat([C[:, :, self.arm_mask], H], 2)
            brad = torch.cat([rad[self.arm_mask], hrad])
            na = int(self.arm_mask.sum())
            pairs = torch.cartesian_prod(torch.arange(na, device=X.device), torch.arange(na, na + nh, device=X.device))
            sc, sv = out["self_collision"]
            hc, hv = self.c["self_collision"].terms(both, brad, pairs)
            out["self_collision"] = (sc + hc, torch.maximum(sv, hv))
            if s.upright:
                u = Tto[:, :3, 2]
                j = 1.0 - (frames[..., 7, :3, :3] @ u[:, None, :, None])[..., 2, 0]
                v = j - self.thr
                out["upright"] = (v.clamp_min(0).pow(2).sum(1), v.amax(1))
        lim = self.c["joint_limits"](X, self.kin.lower, self.kin.upper)
        out["joint_limits"] = (lim.sum(1), lim.amax(1))
        return out

    def evaluate(self, P: Params, Q: Tensor, V: Tensor, m: int, shift: float = 0.0) -> tuple[Tensor, dict[str, Tensor]]:
        """Total weighted cost (B,) and worst violation per constraint (B,) (> 0 means violated)."""
        w = self.cfg.weights
        B = Q.shape[0]
        total = Q.new_zeros(B)
        viol = {k: Q.new_full((B,), -1.0) for k in CONSTRAINTS if k != "ik"}
        paths = [self.path(s, Q, V, m, shift) for s in self.pb.segments]
        Xall = torch.cat(paths, 1)
        Fall = self.robot.frames(Xall)  # one FK pass for every waypoint of every motion
        i0 = 0
        for s, X in zip(self.pb.segments, paths, strict=True):
            F = Fall[:, i0 : i0 + X.shape[1]]
            i0 += X.shape[1]
            for name, (c, v) in self.segment_terms(s, X, P, F).items():
                total = total + w[name] * c
                viol[name] = torch.maximum(viol[name], v)
        T = self.kin.tcp_pose(Q)
        total = total + w["pose"] * self.c["pose"](T, self.targets(P)).sum(1)
        for reg in self.pb.regions:
            xy = reg.xy(P)
            c = self.c["region"](xy, xy.new_tensor(reg.center), xy.new_tensor(reg.half))
            total = total + w["region"] * c
            over = ((xy - xy.new_tensor(reg.center)).abs() - xy.new_tensor(reg.half)).amax(-1)
            viol["region"] = torch.maximum(viol["region"], over)
        for sup in self.pb.supports:
            T_obj = T[:, sup.kf - 1] @ sup.held.T_tcp_obj(P)
            base = T_obj[:, :3, 3] - T_obj[:, :3, 2] * (sup.held.height_m / 2)
            cen, half = base.new_tensor(sup.center), base.new_tensor(sup.half)
            top = base.new_full((B,), sup.top_z)
            fr = base.new_full((B,), sup.footprint_r)
            total = total + w["stability"] * self.c["stability"](base, cen, half, top, fr)
            over = ((base[:, :2] - cen).abs() + fr[:, None] - half).amax(-1)
            v = torch.maximum((base[:, 2] - top).abs() - 2e-3, over)
            viol["stability"] = torch.maximum(viol["stability"], v)
        knots = torch.cat([self.q_start.expand(B, 1, 6), Q, V], 1)
        total = total + w["path_length"] * self.c["path_length"](torch.cat([self.q_start.expand(B, 1, 6), Q], 1))
        total = total + w["joint_margin"] * self.c["joint_margin"](knots, self.kin.lower, self.kin.upper).sum(1)
        return total, viol

    def project(self, P: Params, Q: Tensor) -> tuple[Tensor, Tensor]:
        """Keyframes snapped to their targets: the IK branch nearest Q. -> (Q' (B, K, 6), ok (B,))."""
        with torch.no_grad():
            qs, valid = ik_all(self.kin, self.targets(P))  # (B, K, 8, 6)
            dist = (qs - Q[:, :, None]).abs().sum(-1)
            dist = torch.where(valid, dist, torch.full_like(dist, math.inf))
            best = dist.argmin(-1)
            Qp = torch.gather(qs, 2, best[..., None, None].expand(*best.shape, 1, 6))[:, :, 0]
            ok = valid.any(-1).all(-1)
        return Qp, ok
