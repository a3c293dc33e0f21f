"""Sphere model and analytic SDFs against closed-form distances."""

from __future__ import annotations

import math

import torch

from services.planner.geometry import (
    G_FORE,
    G_GRIP,
    G_SHOULDER,
    G_TOOL,
    G_UPPER,
    G_WRIST1,
    G_WRIST3,
    INFLATE_M,
    arm_spheres,
    sdf_box,
    sdf_cylinder,
    self_collision_pairs,
    tool_spheres,
)
from services.planner.se3 import make_T, rot_z

torch.set_num_threads(1)
D = torch.float64


def _box_T(yaw: float = 0.0, p: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> torch.Tensor:
    return make_T(rot_z(torch.tensor(yaw, dtype=D)), torch.tensor(p, dtype=D))


def test_box_sdf_inside_outside_surface() -> None:
    T = _box_T(0.0, (1.0, 2.0, 3.0))[None]
    half = torch.tensor([[0.1, 0.2, 0.3]], dtype=D)
    pts = torch.tensor(
        [
            [1.0, 2.0, 3.0],  # centre: -min half = -0.1
            [1.05, 2.0, 3.0],  # inside, 0.05 from the +x face
            [1.1, 2.0, 3.0],  # on the +x face
            [1.3, 2.0, 3.0],  # 0.2 outside the +x face
            [1.4, 2.6, 3.0],  # outside an edge: hypot(0.3, 0.4) = 0.5
            [1.4, 2.6, 3.7],  # outside a corner: sqrt(0.3^2 + 0.4^2 + 0.4^2)
            [1.0, 2.0, 2.7],  # on the bottom face
        ],
        dtype=D,
    )
    d = sdf_box(pts, T, half)[:, 0]
    expect = torch.tensor([-0.1, -0.05, 0.0, 0.2, 0.5, math.sqrt(0.09 + 0.16 + 0.16), 0.0], dtype=D)
    assert torch.allclose(d, expect, atol=1e-9)


def test_rotated_box_sdf() -> None:
    # a box turned 90 deg about z swaps its x and y extents
    T = _box_T(math.pi / 2)[None]
    half = torch.tensor([[0.1, 0.3, 0.2]], dtype=D)
    d = sdf_box(torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]], dtype=D), T, half)[:, 0]
    assert torch.allclose(d, torch.tensor([0.2, 0.4], dtype=D), atol=1e-9)


def test_cylinder_sdf_inside_outside_surface() -> None:
    T = _box_T(0.3, (0.5, -0.2, 0.06))[None]
    r = torch.tensor([0.03], dtype=D)
    h = torch.tensor([0.12], dtype=D)
    pts = torch.tensor(
        [
            [0.5, -0.2, 0.06],  # centre: -min(r, h/2) = -0.03
            [0.51, -0.2, 0.06],  # inside, 0.02 from the wall
            [0.53, -0.2, 0.06],  # on the wall
            [0.5, -0.2, 0.12],  # on the top face
            [0.6, -0.2, 0.06],  # 0.07 outside the wall
            [0.5, -0.2, 0.2],  # 0.08 above the top
            [0.5 + 0.03 + 0.03, -0.2, 0.12 + 0.04],  # off the rim: hypot(0.03, 0.04) = 0.05
            [0.5, -0.2 - 0.05, 0.06 + 0.055],  # inside near the top: -(0.06 - 0.055) = -0.005? no: wall
        ],
        dtype=D,
    )
    d = sdf_cylinder(pts, T, r, h)[:, 0]
    # last point: 0.05 from the axis > r, below the top: outside the wall by 0.02
    expect = torch.tensor([-0.03, -0.02, 0.0, 0.0, 0.07, 0.08, 0.05, 0.02], dtype=D)
    assert torch.allclose(d, expect, atol=1e-8)


def test_tilted_cylinder_uses_its_axis() -> None:
    # a cylinder lying along world x (axis rotated 90 deg about y): a point 0.1 along x from the
    # centre of a 0.12-long cylinder is 0.04 beyond its end face
    R = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]], dtype=D)
    T = make_T(R, torch.zeros(3, dtype=D))[None]
    d = sdf_cylinder(
        torch.tensor([[0.1, 0.0, 0.0]], dtype=D), T, torch.tensor([0.03], dtype=D), torch.tensor([0.12], dtype=D)
    )
    assert abs(float(d[0, 0]) - 0.04) < 1e-9


def test_sdf_batched_shapes() -> None:
    pts = torch.zeros(4, 5, 7, 3, dtype=D)
    T = _box_T()[None].expand(3, 4, 4)
    assert sdf_box(pts, T, torch.ones(3, 3, dtype=D)).shape == (4, 5, 7, 3)
    assert sdf_cylinder(pts, T, torch.ones(3, dtype=D), torch.ones(3, dtype=D)).shape == (4, 5, 7, 3)


def test_sphere_model_matches_the_fr5_figures() -> None:
    """The FR5 figures along each link (shoulder 0.087, upper arm 7 spheres, forearm 7 of 0.053-0.076,
    wrists 0.065 and 0.053); the upper arm's middle spheres are 0.063 rather than 0.059 so that they
    cover the sim's link-2 capsule (r 0.058) between centres 71 mm apart (test_coverage.py)."""
    s = arm_spheres(D)
    r = s.radius - INFLATE_M
    g = s.group
    assert abs(float(r[g == G_SHOULDER][0]) - 0.087) < 1e-12
    along = (g == G_UPPER) & (s.center[:, 2] == 0.138)
    up, fo = r[along], r[g == G_FORE]
    assert len(up) == 7 and abs(float(up.min()) - 0.063) < 1e-12 and abs(float(up.max()) - 0.088) < 1e-12
    assert len(fo) == 7 and abs(float(fo.min()) - 0.053) < 1e-12 and abs(float(fo.max()) - 0.076) < 1e-12
    assert abs(float(r[g == G_WRIST1][0]) - 0.065) < 1e-12 and abs(float(r[g == G_WRIST3][0]) - 0.053) < 1e-12


def test_tool_housing_stops_short_of_the_tcp_and_the_fingers_reach_past_the_tcp() -> None:
    for tool, tcp in (("two_finger", 0.150), ("three_finger", 0.170)):
        t = tool_spheres(tool, D)
        r = t.radius - INFLATE_M
        house, grip = t.group == G_TOOL, t.group == G_GRIP
        assert float((t.center[house, 2] + r[house]).max()) <= tcp - 0.04  # well short of the TCP
        assert float((t.center[grip, 2] + r[grip]).max()) >= tcp + 0.025  # the pads' tips
        # the fingers stand open: nothing of the grip within the tool's widest grip of the axis
        assert float((t.center[grip, :2].norm(dim=-1) - r[grip]).min()) > 0.02


def test_self_collision_pairs_skip_a_body_and_its_neighbours() -> None:
    s = arm_spheres(D).cat(tool_spheres("two_finger", D))
    pairs = self_collision_pairs(s)
    g = s.group[pairs]
    assert bool((g[:, 0] != g[:, 1]).all())
    arm = (g <= G_WRIST3).all(1)
    assert bool(((g[arm, 1] - g[arm, 0]).abs() >= 3).all())
    assert bool(((g[:, 0] == G_SHOULDER) & (g[:, 1] == G_WRIST1)).any())  # a real pair is kept
