"""The three end-effectors as MJCF bodies, one builder per tool in ``TOOL_BUILDERS``.

Frames: a tool body's frame is its coupling face. When coupled it coincides with the FR5
``flange`` site (tool +z = flange +z, pointing away from the wrist), and the TCP site
``<tool>_tcp`` sits ``flange_to_tcp_m`` along +z, as in ``models/tools.json``.

Grasping is a *touch-gated weld* (see ``services/sim/lab.py``): fingers are real actuated
slide joints whose pads collide with labware, and an object is welded to the wrist only once
the pads of the mounted tool touch it (both pads of the 2-finger gripper, two or more of the
three fingers, or the suction cup with vacuum on). Friction-only grasps of a 0.1–0.4 kg vessel
carried at up to ~1 m/s need stiff, finely tuned contacts and fail on small solver slips; the
weld keeps the contact condition honest (nothing is held unless it is touched) while making
the carry itself exact, which is what the liquid and tilt measurements need.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from models import Tool

FINGER_PAD_HALF_M = (0.008, 0.012, 0.025)
"""Half-sizes (x, y, z) of a finger pad box; x is the closing direction."""

CUP_RADIUS_M = 0.016
CUP_HALF_HEIGHT_M = 0.005

PAD_SOLVER = 'solref="0.004 1" solimp="0.95 0.99 0.001"'
"""Stiff pad contacts: with the defaults a 40 g finger sinks ~3 mm into the vessel it squeezes."""
NO_CONTACT = 'contype="0" conaffinity="0"'
"""Tool housings, like the arm, collide with nothing: only pads and cups touch (the planner keeps
housings clear of the world)."""
PALM_BOTTOM_M = 0.09
FINGER_KP = 300.0
FINGER_FORCE_N = 20.0
LABWARE_BIT = 2
PAD_CONTYPE = 4
PAD_CONAFFINITY = 0


@dataclass(frozen=True)
class ToolParts:
    """MJCF of one tool plus the names the Lab needs to drive and watch it."""

    body_xml: str
    actuator_xml: str
    pad_geoms: tuple[str, ...]
    finger_actuators: tuple[str, ...]
    min_pads_touching: int
    open_half_width_m: float


COUPLING_MASS_KG = 0.05
PAD_MASS_KG = 0.03
FINGER_LINK_MASS_KG = 0.01
SUCTION_CUP_MASS_KG = 0.02


def _coupling(name: str, rgba: str) -> str:
    return (
        f'<geom name="{name}_coupling" type="cylinder" size="0.04 0.0075" pos="0 0 0.0075" rgba="{rgba}"'
        f' mass="{COUPLING_MASS_KG}" {NO_CONTACT}/>'
    )


def _housing_mass(tool: Tool, n_fingers: int, cup: bool) -> float:
    """What is left of ``tool.mass_kg`` for the housing, so the whole tool weighs what tools.json says."""
    rest = COUPLING_MASS_KG + n_fingers * (PAD_MASS_KG + FINGER_LINK_MASS_KG) + (SUCTION_CUP_MASS_KG if cup else 0.0)
    if tool.mass_kg <= rest:
        raise ValueError(f"tool mass {tool.mass_kg} kg is less than its parts ({rest} kg)")
    return tool.mass_kg - rest


def _fingers(name: str, tool: Tool, angles_rad: tuple[float, ...], rgba: str) -> tuple[str, list[str]]:
    """Radial slide-joint fingers at the TCP height; joint value = pad inner face's distance from the axis."""
    tcp = tool.flange_to_tcp_m
    half_open = max(tool.max_grip_width_m / 2, 0.01)
    px, py, pz = FINGER_PAD_HALF_M
    link_half = (tcp - PALM_BOTTOM_M - pz) / 2
    xml, pads = [], []
    for k, a in enumerate(angles_rad):
        # Finger frame: its x axis points radially outward, so the slide joint opens along +x.
        quat = f"{math.cos(a / 2):.9f} 0 0 {math.sin(a / 2):.9f}"
        pad = f"{name}_pad{k}"
        pads.append(pad)
        xml.append(
            f'<body name="{name}_finger{k}" pos="0 0 {tcp:.6f}" quat="{quat}">'
            f'<joint name="{name}_f{k}" type="slide" axis="1 0 0" range="0.004 {half_open:.6f}"'
            ' damping="5" armature="0.01"/>'
            f'<geom name="{pad}" type="box" size="{px} {py} {pz}" pos="{px} 0 0" mass="{PAD_MASS_KG}" rgba="{rgba}"'
            f' contype="{PAD_CONTYPE}" conaffinity="{PAD_CONAFFINITY}" friction="1.2 0.01 0.001" {PAD_SOLVER}/>'
            f'<geom type="box" size="{px} {py * 0.8:.4f} {link_half:.5f}" pos="{px} 0 {-(link_half + pz):.5f}"'
            f' contype="0" conaffinity="0" mass="{FINGER_LINK_MASS_KG}" rgba="{rgba}"/>'
            "</body>"
        )
    return "".join(xml), pads


def _finger_actuators(name: str, n: int, tool: Tool) -> str:
    half_open = max(tool.max_grip_width_m / 2, 0.01)
    return "".join(
        f'<position name="{name}_a{k}" joint="{name}_f{k}" kp="{FINGER_KP}" kv="10"'
        f' ctrlrange="0.004 {half_open:.6f}" forcerange="-{FINGER_FORCE_N} {FINGER_FORCE_N}"/>'
        for k in range(n)
    )


def two_finger(name: str, tool: Tool) -> ToolParts:
    fingers, pads = _fingers(name, tool, (0.0, math.pi), "0.15 0.15 0.18 1")
    body = (
        _coupling(name, "0.3 0.3 0.35 1")
        + f'<geom type="box" size="0.055 0.025 0.0375" pos="0 0 0.0525" rgba="0.2 0.45 0.8 1"'
        f' mass="{_housing_mass(tool, 2, False):.6f}" {NO_CONTACT}/>' + fingers
    )
    acts = _finger_actuators(name, 2, tool)
    return ToolParts(body, acts, tuple(pads), tuple(f"{name}_a{k}" for k in range(2)), 2, tool.max_grip_width_m / 2)


def three_finger(name: str, tool: Tool) -> ToolParts:
    fingers, pads = _fingers(name, tool, (0.0, 2 * math.pi / 3, 4 * math.pi / 3), "0.15 0.15 0.18 1")
    body = (
        _coupling(name, "0.3 0.3 0.35 1")
        + f'<geom type="cylinder" size="0.05 0.0375" pos="0 0 0.0525" rgba="0.85 0.5 0.15 1"'
        f' mass="{_housing_mass(tool, 3, False):.6f}" {NO_CONTACT}/>' + fingers
    )
    acts = _finger_actuators(name, 3, tool)
    return ToolParts(body, acts, tuple(pads), tuple(f"{name}_a{k}" for k in range(3)), 2, tool.max_grip_width_m / 2)


def suction(name: str, tool: Tool) -> ToolParts:
    tcp = tool.flange_to_tcp_m
    shaft_half = (tcp - 0.015 - 2 * CUP_HALF_HEIGHT_M) / 2
    body = (
        _coupling(name, "0.3 0.3 0.35 1")
        + f'<geom type="cylinder" size="0.012 {shaft_half:.5f}" pos="0 0 {0.015 + shaft_half:.5f}"'
        f' rgba="0.3 0.7 0.35 1" mass="{_housing_mass(tool, 0, True):.6f}" {NO_CONTACT}/>'
        + f'<geom name="{name}_pad0" type="cylinder" size="{CUP_RADIUS_M} {CUP_HALF_HEIGHT_M}"'
        f' pos="0 0 {tcp - CUP_HALF_HEIGHT_M:.5f}" rgba="0.1 0.1 0.1 1" mass="{SUCTION_CUP_MASS_KG}"'
        f' contype="{PAD_CONTYPE}" conaffinity="{PAD_CONAFFINITY}" {PAD_SOLVER}/>'
    )
    return ToolParts(body, "", (f"{name}_pad0",), (), 1, 0.0)


TOOL_BUILDERS: dict[str, Callable[[str, Tool], ToolParts]] = {
    "two_finger": two_finger,
    "three_finger": three_finger,
    "suction": suction,
}


def build_tool(name: str, tool: Tool) -> ToolParts:
    """MJCF parts of the tool ``name``. Raises ValueError listing the known tools."""
    try:
        builder = TOOL_BUILDERS[name]
    except KeyError:
        raise ValueError(f"unknown tool {name!r}; tools: {', '.join(TOOL_BUILDERS)}") from None
    return builder(name, tool)
