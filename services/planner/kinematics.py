"""Batched forward kinematics of the FR5-like arm, read from ``models/fr5.xml``, plus the tool TCP.

The chain is parsed once with pytorch-kinematics (the single arm description that the sim also
loads); its fixed body offsets are then multiplied by our own batched code so that every link frame
comes out of one pass, in float32 or float64, differentiable by plain autograd.

Frames: ``base`` is the arm base on the table top (z up). Link ``i`` (1..6) is the frame of joint
``ji`` after its rotation; the flange is 0.1 m along link 6's z; the TCP is ``tcp_offset_m`` further
along the flange z (the tool points along flange +z).
"""

from __future__ import annotations

import functools

import pytorch_kinematics as pk
import pytorch_kinematics.mjcf as pk_mjcf
import torch
from torch import Tensor

from models import ARM_JOINTS, ARM_MJCF, FLANGE_SITE, load_tools

N_JOINTS = 6


@functools.cache
def _chain_offsets() -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...], tuple[float, ...]]:
    """Fixed parent->body offsets (7 flattened 4x4: link1..link6, flange) and joint limits (rad)."""
    # pk's MJCF loader keys its joint-type map with pybind enums; mujoco 4 hands it np.int32
    # (DEPENDENCIES.md §8), so re-key it with ints before parsing.
    pk_mjcf.JOINT_TYPE_MAP = {int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()}
    chain = pk.build_serial_chain_from_mjcf(ARM_MJCF.read_text(), FLANGE_SITE)
    names = chain.get_joint_parameter_names()
    if tuple(names) != ARM_JOINTS:
        raise ValueError(f"arm joints in {ARM_MJCF.name} are {names}, expected {ARM_JOINTS}")
    offsets: list[tuple[float, ...]] = []
    for frame in chain._serial_frames:
        if frame.joint.joint_type == "revolute":
            axis = frame.joint.axis.tolist()
            if axis != [0.0, 0.0, 1.0]:
                raise ValueError(f"joint {frame.joint.name} axis {axis}: the kinematics assume local z")
            offsets.append(tuple(frame.link.offset.get_matrix()[0].double().flatten().tolist()))
    flange = chain._serial_frames[-1]
    offsets.append(tuple(flange.link.offset.get_matrix()[0].double().flatten().tolist()))
    lo, hi = chain.get_joint_limits()
    return tuple(offsets), tuple(float(x) for x in lo), tuple(float(x) for x in hi)


def tcp_offset_of(tool: str | None) -> float:
    """Flange-to-TCP distance (m) of a mounted tool, 0 for none. Raises ValueError listing tools."""
    if tool is None:
        return 0.0
    tools = load_tools().tools
    if tool not in tools:
        raise ValueError(f"unknown tool {tool!r}; tools: {', '.join(sorted(tools))}")
    return tools[tool].flange_to_tcp_m


class ArmKinematics:
    """FK of the arm with a tool. ``tcp_offset_m`` is the flange-to-TCP distance along flange +z.

    Attributes: ``offsets`` (7, 4, 4) fixed transforms (link1..link6 parent->body, then
    link6->flange); ``lower``/``upper`` (6,) joint limits in rad.
    """

    def __init__(
        self, tcp_offset_m: float = 0.0, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu"
    ) -> None:
        offs, lo, hi = _chain_offsets()
        self.dtype, self.device = dtype, torch.device(device)
        self.tcp_offset_m = float(tcp_offset_m)
        self.offsets = torch.tensor(offs, dtype=dtype, device=self.device).reshape(7, 4, 4)
        self.lower = torch.tensor(lo, dtype=dtype, device=self.device)
        self.upper = torch.tensor(hi, dtype=dtype, device=self.device)
        T_flange_tcp = torch.eye(4, dtype=dtype, device=self.device)
        T_flange_tcp[2, 3] = self.tcp_offset_m
        self.T_flange_tcp = T_flange_tcp
        self.T_link6_tcp = self.offsets[6] @ T_flange_tcp

    @classmethod
    def for_tool(
        cls, tool: str | None, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu"
    ) -> ArmKinematics:
        return cls(tcp_offset_of(tool), dtype=dtype, device=device)

    def link_poses(self, q: Tensor) -> Tensor:
        """T_base_link for links 1..6. q: (..., 6) rad -> (..., 6, 4, 4)."""
        if q.shape[-1] != N_JOINTS:
            raise ValueError(f"q must end in {N_JOINTS} joints, got shape {tuple(q.shape)}")
        c, sn = torch.cos(q), torch.sin(q)
        out = []
        T: Tensor | None = None
        for i in range(N_JOINTS):
            # T_{i} = T_{i-1} @ offset_i @ Rz(q_i); the rotation about z only mixes columns 0 and 1,
            # so it is applied elementwise instead of as a second matrix product
            A = self.offsets[i].expand(*q.shape[:-1], 4, 4) if T is None else T @ self.offsets[i]
            ci, si = c[..., i, None], sn[..., i, None]
            col0, col1 = A[..., :, 0], A[..., :, 1]
            T = torch.stack([ci * col0 + si * col1, ci * col1 - si * col0, A[..., :, 2], A[..., :, 3]], dim=-1)
            out.append(T)
        return torch.stack(out, dim=-3)

    def tcp_pose(self, q: Tensor) -> Tensor:
        """T_base_tcp. q: (..., 6) rad -> (..., 4, 4)."""
        return self.link_poses(q)[..., -1, :, :] @ self.T_link6_tcp

    def flange_pose(self, q: Tensor) -> Tensor:
        """T_base_flange. q: (..., 6) rad -> (..., 4, 4)."""
        return self.link_poses(q)[..., -1, :, :] @ self.offsets[6]

    def within_limits(self, q: Tensor, tol: float = 0.0) -> Tensor:
        """(...,) bool: every joint inside its limits (rad) widened by ``tol``."""
        return ((q >= self.lower - tol) & (q <= self.upper + tol)).all(-1)
