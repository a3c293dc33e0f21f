"""Where a placement may set an object down: a grid cell shrunk by the object's footprint, and kept
out of the circle the shoulder housing sweeps."""

from __future__ import annotations

import math

import pytest

from models import load_layout
from services.planner.problem import SHOULDER_SWEEP_M, SWEEP_CLEARANCE_M, cell_rect

CELLS = [f"G{i}" for i in range(1, 13)]


@pytest.mark.parametrize("footprint_r", [0.02, 0.035, 0.045])
def test_every_placement_keeps_the_footprint_out_of_the_shoulders_circle(footprint_r: float) -> None:
    for cell in CELLS:
        (cx, cy), (hx, hy) = cell_rect(cell, footprint_r)
        corners = [(cx + sx * hx, cy + sy * hy) for sx in (-1, 1) for sy in (-1, 1)]
        # the nearest point of the rectangle to the base axis, not only its corners
        near = math.hypot(max(cx - hx, 0.0), 0.0 if cy - hy <= 0 <= cy + hy else min(abs(cy - hy), abs(cy + hy)))
        assert near - footprint_r >= SHOULDER_SWEEP_M + SWEEP_CLEARANCE_M - 1e-9 or hx <= 1e-3 + 1e-9, cell
        assert all(math.hypot(x, y) > SHOULDER_SWEEP_M for x, y in corners)


def test_only_the_near_row_cells_close_to_the_base_are_clipped() -> None:
    g = load_layout().grid
    for cell in CELLS:
        (cx, cy), (hx, hy) = cell_rect(cell, 0.035)
        full = g.cell_size_m[0] / 2 - 0.035
        assert hy == pytest.approx(g.cell_size_m[1] / 2 - 0.035)
        if cell in ("G2", "G3"):  # centres 0.313 m from the base axis
            assert hx < full and cx - hx > g.centre(cell)[0] - full
            assert cx + hx == pytest.approx(g.centre(cell)[0] + full)  # the far edge stays
        else:
            assert (cx, cy, hx) == pytest.approx((*g.centre(cell), full))
