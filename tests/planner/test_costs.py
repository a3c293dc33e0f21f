"""Each cost term: a closed-form value on a small batch, and autograd against finite differences."""

from __future__ import annotations

import math

import pytest
import torch
from torch.autograd import gradcheck

from services.planner.costs import COSTS, make_cost, upright_threshold
from services.planner.se3 import make_T, rot_x, rot_z
from services.planner.world import WorldTensors

torch.set_num_threads(1)
D = torch.float64


def _g(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_registry_lists_every_term_and_rejects_unknown() -> None:
    assert set(COSTS) == {
        "pose",
        "joint_limits",
        "self_collision",
        "robot_world",
        "held_world",
        "upright",
        "stability",
        "region",
        "path_length",
        "joint_margin",
    }
    with pytest.raises(ValueError, match="pose"):
        make_cost("smoothness")


def test_pose_error_closed_form_and_gradient() -> None:
    c = make_cost("pose", rot_weight=0.5)
    T_t = make_T(torch.eye(3, dtype=D).expand(2, 3, 3), torch.zeros(2, 3, dtype=D))
    angle = torch.tensor([0.3, 1.0], dtype=D)
    T = make_T(rot_z(angle), torch.tensor([[0.01, 0.0, 0.0], [0.0, 0.02, 0.03]], dtype=D))
    # ||R - R*||_F^2 = 4 (1 - cos angle)
    expect = torch.tensor([1e-4, 4e-4 + 9e-4], dtype=D) + 0.5 * 4 * (1 - torch.cos(angle))
    assert torch.allclose(c(T, T_t), expect, atol=1e-12)
    x = torch.tensor([[0.01, 0.0, 0.0, 0.3], [0.0, 0.02, 0.03, 1.0]], dtype=D, requires_grad=True)
    assert gradcheck(lambda v: c(make_T(rot_z(v[:, 3]), v[:, :3]), T_t), (x,))


def test_joint_limits_and_margin() -> None:
    lo, hi = -torch.ones(6, dtype=D), torch.ones(6, dtype=D)
    q = torch.tensor([[1.2, 0, 0, 0, 0, -1.5], [0.95, 0, 0, 0, 0, 0]], dtype=D, requires_grad=True)
    lim = make_cost("joint_limits")(q, lo, hi)
    assert torch.allclose(lim, torch.tensor([0.04 + 0.25, 0.0], dtype=D))
    mar = make_cost("joint_margin", margin_rad=0.1)(q, lo, hi)
    # row 0: 1.2 is 0.3 past the limit -> (0.1 + 0.2)^2; -1.5 -> (0.1 + 0.5)^2; row 1: (0.1 - 0.05)^2
    assert torch.allclose(mar, torch.tensor([0.09 + 0.36, 0.0025], dtype=D))
    assert gradcheck(lambda v: make_cost("joint_limits")(v, lo, hi), (q,))
    assert gradcheck(lambda v: make_cost("joint_margin", margin_rad=0.1)(v, lo, hi), (q,))


def test_self_collision_closed_form_and_gradient() -> None:
    c = make_cost("self_collision")
    centers = torch.tensor([[[0, 0, 0], [0.15, 0, 0], [1, 0, 0]], [[0, 0, 0], [0.3, 0, 0], [0.3, 0.05, 0]]], dtype=D)
    radii = torch.tensor([0.1, 0.1, 0.05], dtype=D)
    pairs = torch.tensor([[0, 1], [0, 2], [1, 2]])
    # batch 0: pair (0,1) overlaps 0.05; batch 1: pair (1,2) overlaps 0.1 (pair (0,1) touches nothing)
    assert torch.allclose(c(centers, radii, pairs), torch.tensor([0.05**2, 0.1**2], dtype=D))
    x = centers.clone().requires_grad_(True)
    assert gradcheck(lambda v: c(v, radii, pairs), (x,))


def _world() -> WorldTensors:
    box_T = make_T(torch.eye(3, dtype=D)[None], torch.tensor([[0.5, 0.0, 0.05]], dtype=D))
    cyl_T = make_T(torch.eye(3, dtype=D)[None], torch.tensor([[0.0, 0.5, 0.06]], dtype=D))
    return WorldTensors(
        ["table", "box", "cyl"],
        0.0,
        box_T,
        torch.tensor([[0.05, 0.05, 0.05]], dtype=D),
        cyl_T,
        torch.tensor([0.03], dtype=D),
        torch.tensor([0.12], dtype=D),
    )


def test_robot_world_closed_form_and_gradient() -> None:
    c = make_cost("robot_world")
    w = _world()
    centers = torch.tensor(
        [
            [[0.5, 0.0, 0.14], [0.0, 0.5, 0.3], [2.0, 2.0, 0.01]],  # 0.04 above the box (r 0.05): pen 0.01;
            [[0.0, 0.56, 0.06], [0.3, 0.3, 0.5], [0.3, 0.3, 0.5]],  # 0.03 off the cylinder wall: pen 0.02
        ],
        dtype=D,
    )
    radii = torch.tensor([0.05, 0.05, 0.03], dtype=D)
    # batch 0 also has a sphere 0.01 above the table with r 0.03: pen 0.02
    expect = torch.tensor([0.01**2 + 0.02**2, 0.02**2], dtype=D)
    assert torch.allclose(c(centers, radii, w), expect, atol=1e-12)
    _, worst = c.terms(centers, radii, w)
    assert torch.allclose(worst, torch.tensor([0.02, 0.02], dtype=D))
    x = centers.clone().requires_grad_(True)
    assert gradcheck(lambda v: c(v, radii, w), (x,))
    # the sparse evaluation equals the dense one
    dense, _ = c.dense_terms(centers, radii, w)
    assert torch.allclose(dense, expect, atol=1e-12)


def test_held_world_allows_resting_contact() -> None:
    c = make_cost("held_world")  # margin -1 mm: touching the support is free, sinking 3 mm is not
    w = _world()
    centers = torch.tensor([[[1.0, 1.0, 0.03]], [[1.0, 1.0, 0.027]]], dtype=D)
    radii = torch.tensor([0.03], dtype=D)
    assert torch.allclose(c(centers, radii, w), torch.tensor([0.0, 0.002**2], dtype=D), atol=1e-15)
    x = centers.clone().requires_grad_(True)
    assert gradcheck(lambda v: c(v, radii, w), (x,))


def test_upright_is_one_minus_cos_tilt() -> None:
    tilt = torch.tensor([0.0, math.radians(3.0), math.radians(10.0)], dtype=D)
    R = rot_x(tilt)
    u = torch.tensor([0.0, 0.0, 1.0], dtype=D).expand(3, 3)
    j = make_cost("upright", hinge=False)(R, u)
    assert torch.allclose(j, 1 - torch.cos(tilt))
    thr = upright_threshold(5.0)
    assert abs(thr - (1 - math.cos(math.radians(5.0)))) < 1e-15
    h = make_cost("upright")(R, u)
    assert torch.allclose(h, torch.tensor([0.0, 0.0, (1 - math.cos(math.radians(10.0)) - thr) ** 2], dtype=D))
    x = torch.tensor([0.02, 0.3], dtype=D, requires_grad=True)
    assert gradcheck(lambda v: make_cost("upright")(rot_x(v), u[:2]), (x,))
    assert gradcheck(lambda v: make_cost("upright", hinge=False)(rot_x(v), u[:2]), (x,))


def test_stability_and_region() -> None:
    st = make_cost("stability")
    base = torch.tensor([[0.0, 0.0, 0.062], [0.05, 0.0, 0.06]], dtype=D, requires_grad=True)
    cen = torch.zeros(2, 2, dtype=D)
    half = torch.full((2, 2), 0.07, dtype=D)
    top = torch.full((2,), 0.06, dtype=D)
    r = torch.full((2,), 0.035, dtype=D)
    # row 0: 2 mm above the top face; row 1: footprint overhangs by 0.05 + 0.035 - 0.07 = 0.015 in x
    assert torch.allclose(st(base, cen, half, top, r), torch.tensor([0.002**2, 0.015**2], dtype=D))
    assert gradcheck(lambda v: st(v, cen, half, top, r), (base,))
    rg = make_cost("region", margin_m=0.01)
    xy = torch.tensor([[0.33, 0.27], [0.45, 0.0]], dtype=D, requires_grad=True)
    c = torch.tensor([[0.30, 0.27], [0.45, 0.09]], dtype=D)
    h = torch.tensor([[0.05, 0.06], [0.05, 0.06]], dtype=D)
    # row 0 inside (0.03 < 0.04); row 1 is 0.09 off in y against 0.05 allowed: 0.04^2
    assert torch.allclose(rg(xy, c, h), torch.tensor([0.0, 0.04**2], dtype=D))
    assert gradcheck(lambda v: rg(v, c, h), (xy,))


def test_path_length() -> None:
    q = torch.zeros(2, 3, 6, dtype=D)
    q[0, 1, 0], q[0, 2, 0] = 0.1, 0.3
    q[1, 2, 5] = 0.5
    pl = make_cost("path_length")
    assert torch.allclose(pl(q), torch.tensor([0.01 + 0.04, 0.25], dtype=D))
    x = torch.randn(2, 4, 6, generator=_g(3), dtype=D).requires_grad_(True)
    assert gradcheck(lambda v: pl(v), (x,))
