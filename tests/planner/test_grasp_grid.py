"""bench/grasp_grid.py: the exhaustive grid over a scene's first grasp."""

from __future__ import annotations

import json
import math
import pathlib

from bench.grasp_grid import grid, main
from services.planner.problem import SIDE_YAWS


def test_the_side_grid_spans_eq_4_to_6() -> None:
    g = grid("side", 0.09, 30.0, 3)
    assert len(g["alpha"]) == 12 * len(SIDE_YAWS) * 3
    assert min(g["tz"]) == -0.03 and max(g["tz"]) == 0.03 and set(g["yaw"]) == set(SIDE_YAWS)
    assert max(g["alpha"]) < 2 * math.pi and grid("top", 0.09, 90.0, 3) == {"theta": [0.0, math.pi / 2, math.pi,
                                                                                       3 * math.pi / 2]}


def test_a_scene_behind_the_stirrer_has_no_clear_grasp_and_an_open_one_has_many(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "g.json"
    assert main(["--task", "transfer", "--seeds", "20-21", "--alpha-step-deg", "6", "--heights", "3",
                 "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    clear = {r["seed"]: r["clear"] for r in doc["rows_detail"]}
    assert clear[21] == 0 and clear[20] > 10
    assert doc["summary"]["scenes_without_a_clear_grasp"] == [21]
    assert "| 21 | beaker_A | 720 | 0 | - |" in out.with_suffix(".md").read_text()
