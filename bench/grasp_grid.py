"""Is a benchmark scene's first grasp possible at all? An exhaustive grid over the grasp's parameters.

For each seeded scene of bench/planner.py, the first block of its skeleton (the Pick or SidePick of the
object the task moves) is evaluated on a grid instead of random particles: a SidePick over its approach
angle alpha (every ``--alpha-step-deg``), its four yaws and ``--heights`` heights in its range (paper eqs.
4-6); a top Pick over its rotation theta. A grasp counts as clear when its pre-grasp, grasp and lift
keyframes each have an IK branch within the joint limits whose robot and tool spheres clear the static
world under the planner's margins (the test the planner conditions its particles on,
``services.planner.seeding.block_clear``). Every plan needs such a grasp, so a scene where no grid point is
clear is one the planner cannot be expected to solve, up to the grid's resolution; a scene with clear
grasps says nothing more (the rest of the plan may still fail).

    python bench/grasp_grid.py --task transfer --seeds 0-29 --out out/grasp_grid.json

Writes the JSON (per seed: grid size, clear grasps, the alpha range they span) and a Markdown table
beside it. One thread.
"""

from __future__ import annotations

import argparse
import itertools
import math
import pathlib
import sys
import time

import torch

from bench.common import parse_seeds, write_report
from schemas.planner import PlanRequest
from services.planner.evaluator import Evaluator
from services.planner.optimizer import OptimizerCfg
from services.planner.problem import SIDE_YAWS
from services.planner.robot import RobotModel
from services.planner.scenes import START_CONFIGS, TASK_TOOLS, YAWS, random_scene
from services.planner.seeding import block_clear
from services.planner.skeletons import build_problem
from services.planner.world import build_world, scene_from_request


def grid(kind: str, h: float, alpha_step_deg: float, heights: int) -> dict[str, list[float]]:
    """Parameter columns of the grid: alpha x yaw x height for a side grasp, theta for a top grasp."""
    n = round(360 / alpha_step_deg)
    angles = [2 * math.pi * k / n for k in range(n)]
    if kind == "side":
        tz = [-h / 3 + 2 * h / 3 * k / (heights - 1) for k in range(heights)] if heights > 1 else [0.0]
        rows = list(itertools.product(angles, SIDE_YAWS, tz))
        return {"alpha": [r[0] for r in rows], "yaw": [r[1] for r in rows], "tz": [r[2] for r in rows]}
    return {"theta": angles}


def scene_grid(task: str, seed: int, alpha_step_deg: float, heights: int, yaw: str) -> dict[str, object]:
    world, goal, tool = random_scene(task, seed, yaw=yaw)
    req = PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=START_CONFIGS["park"], seed=seed)
    scene = scene_from_request(req.world, req.goal, req.tool)
    robot = RobotModel.shared(tool, "cpu")
    probe = build_problem(scene, goal, tool, 1, seed=0, dtype=robot.kin.dtype)
    blk = probe.blocks[0]
    keys = list(probe.params)[blk.params_start:blk.params_end]
    obj = keys[0].split(":")[0]
    kind = "side" if any(k.endswith(":alpha") for k in keys) else "top"
    o = next(x for x in scene.objects if x.id == obj)
    h = o.height_m if o.primitive == "cylinder" else o.size_m[2]
    cols = grid(kind, h, alpha_step_deg, heights)
    n = len(next(iter(cols.values())))
    pb = build_problem(scene, goal, tool, n, seed=0, dtype=robot.kin.dtype)
    names = {"alpha": f"{obj}:alpha", "yaw": f"fixed:{obj}:yaw", "tz": f"{obj}:tz", "theta": f"{obj}:theta"}
    for c, values in cols.items():
        pb.params[names[c]] = torch.tensor(values, dtype=robot.kin.dtype)
    static = build_world(scene, exclude=pb.moved, dtype=robot.kin.dtype, device=robot.device)
    q0 = torch.tensor(START_CONFIGS["park"], dtype=robot.kin.dtype)
    ev = Evaluator(pb, robot, static, q0, OptimizerCfg())
    fns = [fn for _, fn in pb.keyframes[blk.kf_start:blk.kf_end]]
    t0 = time.perf_counter()
    ok = block_clear(ev, pb.params, fns, torch.arange(n))
    first = "alpha" if kind == "side" else "theta"
    clear = [math.degrees(a) for a, g in zip(cols[first], ok.tolist(), strict=True) if g]
    return {"task": task, "seed": seed, "object": obj, "grasp": kind, "grid": n, "clear": len(clear),
            f"{first}_deg_min": min(clear) if clear else None, f"{first}_deg_max": max(clear) if clear else None,
            "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="transfer", choices=tuple(TASK_TOOLS))
    ap.add_argument("--seeds", default="0-29")
    ap.add_argument("--alpha-step-deg", type=float, default=3.0)
    ap.add_argument("--heights", type=int, default=5)
    ap.add_argument("--yaw", default="facing", choices=YAWS)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    try:
        seeds = parse_seeds(a.seeds)
    except ValueError as exc:
        ap.error(str(exc))
    torch.set_num_threads(1)
    rows = []
    for s in seeds:
        r = scene_grid(a.task, s, a.alpha_step_deg, a.heights, a.yaw)
        rows.append(r)
        print(f"{a.task} seed {s:3d} {r['object']}: {r['clear']}/{r['grid']} {r['grasp']} grasps clear "
              f"({r['seconds']:.1f} s)", file=sys.stderr, flush=True)
    none = [r["seed"] for r in rows if r["clear"] == 0]
    summary = {"task": a.task, "seeds": a.seeds, "alpha_step_deg": a.alpha_step_deg, "heights": a.heights,
               "scenes": len(rows), "scenes_without_a_clear_grasp": none}
    angle = "alpha" if rows and rows[0]["grasp"] == "side" else "theta"
    table = [[r["seed"], r["object"], r["grid"], r["clear"],
              "-" if r["clear"] == 0 else f"{r[angle + '_deg_min']:.0f}-{r[angle + '_deg_max']:.0f}"] for r in rows]
    out = pathlib.Path(a.out)
    text = write_report(out, summary=summary, header=["seed", "object", "grid", "clear", f"{angle} (deg)"], rows=table,
                        title=f"{a.task}: clear first grasps on the grid", rows_detail=rows)
    out.with_suffix(".md").write_text(text + "\n")
    print(f"{len(none)} of {len(rows)} scenes have no clear grasp on the grid: seeds {none}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
