"""Scene plans: no overlaps, grid objects inside their cells, spares inside the storage strips."""

import math

import numpy as np
import pytest

from models import load_labware, load_layout
from services.sim.placement import (
    ARM_JITTER_RAD,
    GAP_M,
    HOME_Q,
    Placement,
    ScenePlan,
    _corners,
    default_plan,
    footprint_half,
    plan_with,
    random_plan,
    rects_overlap,
)


def _check(plan: ScenePlan) -> None:
    layout = load_layout()
    grid, st = layout.grid, layout.storage
    assert sorted(p.object_id for p in plan.placements) == sorted(load_labware().instances)
    quads = []
    for p in plan.placements:
        quad = _corners(p.x_m, p.y_m, p.yaw_rad, footprint_half(p.object_id), 0.0)
        if p.cell is not None:
            cx, cy = grid.centre(p.cell)
            hx, hy = grid.cell_size_m[0] / 2, grid.cell_size_m[1] / 2
            assert np.all(np.abs(quad - [cx, cy]) <= [hx + 1e-9, hy + 1e-9]), p
            assert p.cell not in {e.cell for e in layout.equipment.values()}
        else:
            strip = st if p.y_m < 0 else st["left"]
            assert isinstance(strip, dict)
            (x0, x1), (y0, y1) = strip["x_range_m"], strip["y_range_m"]
            assert quad[:, 0].min() >= x0 and quad[:, 0].max() <= x1 and quad[:, 1].min() >= y0 and quad[:, 1].max() <= y1, p
        quads.append(_corners(p.x_m, p.y_m, p.yaw_rad, footprint_half(p.object_id), GAP_M / 2 - 1e-6))
    for i in range(len(quads)):
        for j in range(i):
            assert not rects_overlap(quads[i], quads[j]), (plan.placements[i], plan.placements[j])


def test_default_plan_is_valid() -> None:
    plan = default_plan()
    _check(plan)
    assert plan.arm_q_rad == HOME_Q


@pytest.mark.parametrize("seed", range(20))
def test_random_plans_are_valid_and_seeded(seed: int) -> None:
    plan = random_plan(np.random.default_rng(seed))
    _check(plan)
    assert np.max(np.abs(np.subtract(plan.arm_q_rad, HOME_Q))) <= ARM_JITTER_RAD
    assert 4 <= sum(p.cell is not None for p in plan.placements) <= 7
    assert random_plan(np.random.default_rng(seed)) == plan
    lw = load_labware()
    for obj, ml in plan.fills_ml.items():
        assert 0.2 <= ml / lw.kinds[lw.kind_of(obj)].capacity_ml <= 0.6


def test_overlap_test_on_known_squares() -> None:
    a = _corners(0.0, 0.0, 0.0, (0.05, 0.05), 0.0)
    assert rects_overlap(a, _corners(0.09, 0.0, 0.0, (0.05, 0.05), 0.0))
    assert not rects_overlap(a, _corners(0.11, 0.0, 0.0, (0.05, 0.05), 0.0))
    # Turned 45°, a square's corner reaches 0.05 * sqrt(2) = 0.0707 from its centre.
    assert rects_overlap(a, _corners(0.12, 0.0, math.pi / 4, (0.05, 0.05), 0.0))
    assert not rects_overlap(a, _corners(0.125, 0.0, math.pi / 4, (0.05, 0.05), 0.0))


def test_plan_with_keeps_the_given_cells_and_stores_every_other_object() -> None:
    grid = load_layout().grid
    given = tuple(Placement(o, *grid.centre(c), 0.0, c) for o, c in (("beaker_A", "G1"), ("flask_B", "G6")))
    plan = plan_with(given, HOME_Q, {"beaker_A": 50.0}, np.random.default_rng(3))
    _check(plan)
    assert plan.placements[:2] == given
    assert all(p.cell is None for p in plan.placements[2:])
    assert plan.fills_ml == {"beaker_A": 50.0}


def test_plan_with_refuses_an_object_on_a_device() -> None:
    layout = load_layout()
    cell = layout.equipment["scale"].cell
    with pytest.raises(RuntimeError, match=f"flask_B stands in {cell}"):
        plan_with((Placement("flask_B", *layout.grid.centre(cell), 0.0, cell),), HOME_Q, {}, np.random.default_rng(0))

    with pytest.raises(RuntimeError, match="19 objects left for 18 storage slots"):
        plan_with((Placement("flask_B", *layout.grid.centre("G1"), 0.0, "G1"),), HOME_Q, {}, np.random.default_rng(0))
