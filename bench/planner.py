"""Table 4 of the paper, reproduced: batched joint optimisation vs sequential binding.

Both planners run on the same seeded random scenes (services/planner/scenes.py), with the same
kinematics, sphere model, constraints, final fcl check and time budget; only the search differs.
Failures and time-outs are counted, never skipped; a failed trial's time counts at the budget in
the all-trials statistics. "early term." is the paper's failure mode (the sequential planner's
streams exhausted); "stopped early" is the batched planner ending before its step budget because a
particle satisfied every constraint.

    python bench/planner.py --seeds 0-29 --tasks transfer,move,stir --planners batched,sequential --out bench.json
    python bench/planner.py --seeds 0-2 --tasks move --particles 128 --out /tmp/quick.json
    python bench/planner.py --seeds 0-29 --planners batched --device cuda --out gpu.json   # untested here
    python bench/planner.py --merge a.json b.json --out all.json   # one summary of runs split over cores

The JSON (``summary``, ``config``, ``trials``) is rewritten after every trial, so a killed run keeps what it
measured; the Markdown table goes to stdout and beside the JSON (``.md``).

``--device`` places the batched planner's tensors (cpu or cuda); the sequential baseline binds one
sample at a time and runs on the CPU either way.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import statistics
import sys
import time
from dataclasses import dataclass, replace

import torch

from bench.common import parse_seeds, read_trials, write_partial
from schemas.planner import PlanReply, PlanRequest
from services.planner.optimizer import OptimizerCfg
from services.planner.planner import plan
from services.planner.scenes import Q_HOME, START_CONFIGS, TASK_TOOLS, YAWS, random_scene
from services.planner.sequential import SequentialCfg, plan_sequential

PLANNERS = ("batched", "sequential")
PAPER = {  # Table 4: success %, mean +- std over successes (s)
    ("transfer", "batched"): (100.0, "31.18 ± 1.44"),
    ("transfer", "sequential"): (66.7, "7.21 ± 10.26"),
    ("move", "batched"): (100.0, "17.60 ± 3.55"),
    ("move", "sequential"): (83.3, "0.17 ± 0.12"),
    ("stir", "batched"): (100.0, "28.83 ± 1.00"),
    ("stir", "sequential"): (60.0, "0.79 ± 0.70"),
}


@dataclass
class Trial:
    task: str
    planner: str
    seed: int
    status: str  # success | timeout | early_termination | failed
    time_s: float
    max_tilt_deg: float
    detail: str = ""
    stopped_early: bool = False  # batched: satisfied before its step budget ran out


def run_trial(task: str, planner: str, seed: int, budget_s: float, cfg: OptimizerCfg,
              q_start: tuple[float, ...] = START_CONFIGS["park"], yaw: str = "facing") -> Trial:
    world, goal, tool = random_scene(task, seed, yaw=yaw)
    t0 = time.perf_counter()
    if planner == "batched":
        req = PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=q_start, seed=seed, time_budget_s=budget_s)  # type: ignore[arg-type]
        r = plan(req, cfg)
        dt = time.perf_counter() - t0
        if isinstance(r, PlanReply):
            # early termination = stopped before the step budget because enough particles satisfied
            return Trial(
                task,
                planner,
                seed,
                "success",
                dt,
                r.stats.max_tilt_deg,
                f"attempts={r.stats.attempts} steps={r.stats.steps}",
                stopped_early=r.stats.steps < cfg.max_steps * r.stats.attempts,
            )
        status = "timeout" if r.code == "timeout" else "failed"
        return Trial(task, planner, seed, status, dt, math.nan, r.message)
    res = plan_sequential(world, goal, tool, q_start, seed, SequentialCfg(budget_s=budget_s))
    return Trial(task, planner, seed, res.status, res.time_s, res.max_tilt_deg, res.detail)


def summarise(trials: list[Trial], budget_s: float) -> dict[str, float | int]:
    n = len(trials)
    ok = [t for t in trials if t.status == "success"]
    all_t = [t.time_s if t.status == "success" else budget_s for t in trials]
    ok_t = [t.time_s for t in ok]
    tilts = [t.max_tilt_deg for t in ok if not math.isnan(t.max_tilt_deg)]

    def q(xs: list[float], p: float) -> float:
        xs = sorted(xs)
        return xs[min(len(xs) - 1, max(0, math.ceil(p * len(xs)) - 1))] if xs else math.nan

    return {
        "n": n,
        "success_rate": len(ok) / n if n else math.nan,
        "mean_s": statistics.fmean(all_t) if all_t else math.nan,
        "std_s": statistics.pstdev(all_t) if len(all_t) > 1 else 0.0,
        "mean_success_s": statistics.fmean(ok_t) if ok_t else math.nan,
        "std_success_s": statistics.pstdev(ok_t) if len(ok_t) > 1 else 0.0,
        "median_s": statistics.median(all_t) if all_t else math.nan,
        "p95_s": q(all_t, 0.95),
        "timeout_rate": sum(t.status == "timeout" for t in trials) / n if n else math.nan,
        "early_termination_rate": sum(t.status == "early_termination" for t in trials) / n if n else math.nan,
        "failed_rate": sum(t.status == "failed" for t in trials) / n if n else math.nan,
        "stopped_early_rate": sum(t.stopped_early for t in trials) / n if n else math.nan,
        "max_tilt_deg": max(tilts) if tilts else math.nan,
    }


def table(summary: dict[str, dict[str, dict[str, float | int]]]) -> str:
    rows = [
        "| task | planner | n | success % | time all (s) | time successes (s) | median (s) | p95 (s) | "
        "time-out % | early term. % | stopped early % | worst carry tilt (°) | paper success % | paper time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task, per in summary.items():
        for planner, s in per.items():
            ps, pt = PAPER.get((task, planner), (math.nan, ""))
            rows.append(
                f"| {task} | {planner} | {s['n']} | {100 * s['success_rate']:.1f} | {s['mean_s']:.2f} ± {s['std_s']:.2f} | "
                f"{s['mean_success_s']:.2f} ± {s['std_success_s']:.2f} | {s['median_s']:.2f} | {s['p95_s']:.2f} | "
                f"{100 * s['timeout_rate']:.1f} | {100 * s['early_termination_rate']:.1f} | "
                f"{100 * s['stopped_early_rate']:.1f} | {s['max_tilt_deg']:.3f} | "
                f"{ps:.1f} | {pt} |"
            )
    return "\n".join(rows)


def step_timing(tasks: list[str], sizes: list[int], device: str, steps: int = 10) -> dict[str, dict[int, float]]:
    """Median ms per optimiser step (cost + backward + Adam) for each task and particle count."""
    from services.planner.evaluator import Evaluator
    from services.planner.robot import RobotModel
    from services.planner.seeding import seed_keyframes
    from services.planner.skeletons import build_problem
    from services.planner.world import build_world, scene_from_request

    out: dict[str, dict[int, float]] = {}
    for task in tasks:
        world, goal, tool = random_scene(task, 0)
        scene = scene_from_request(world, goal, tool)
        robot = RobotModel(tool, device=device)
        out[task] = {}
        for B in sizes:
            pb = build_problem(scene, goal, tool, B, seed=0, dtype=robot.kin.dtype, device=device)
            static = build_world(scene, exclude=pb.moved, device=device)
            ev = Evaluator(pb, robot, static, torch.tensor(Q_HOME, device=device), OptimizerCfg(device=device))
            Q, _ = seed_keyframes(ev, pb.params, pb.generator)
            V = torch.zeros(B, ev.n_via, 6, device=device)
            Q.requires_grad_(True)
            V.requires_grad_(True)
            adam = torch.optim.Adam([Q, V], lr=0.01)
            times = []
            for _ in range(steps):
                t0 = time.perf_counter()
                adam.zero_grad()
                total, _ = ev.evaluate(pb.params, Q, V, OptimizerCfg().samples_per_piece)
                total.sum().backward()
                adam.step()
                if device == "cuda":
                    torch.cuda.synchronize()
                times.append(time.perf_counter() - t0)
            out[task][B] = 1000 * statistics.median(times)
            print(f"step timing {task:9s} B={B:5d}: {out[task][B]:7.1f} ms/step", file=sys.stderr, flush=True)
    return out


def summarise_all(trials: list[Trial], budget_s: float) -> dict[str, dict[str, dict[str, float | int]]]:
    """summary[task][planner] over ``trials``, tasks and planners in order of first appearance."""
    tasks = list(dict.fromkeys(t.task for t in trials))
    planners = list(dict.fromkeys(t.planner for t in trials))
    return {t: {p: summarise([x for x in trials if x.task == t and x.planner == p], budget_s) for p in planners
                if any(x.task == t and x.planner == p for x in trials)} for t in tasks}


def report(out: pathlib.Path, trials: list[Trial], config: dict[str, object], budget_s: float) -> None:
    """The final JSON and the Markdown table (stdout and ``out`` with suffix .md)."""
    summary = summarise_all(trials, budget_s)
    write_partial(out, summary, config, trials)
    text = table(summary)
    out.with_suffix(".md").write_text(text + "\n")
    print(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-29", help="inclusive range A-B")
    ap.add_argument("--tasks", default="transfer,move,stir")
    ap.add_argument("--planners", default="batched,sequential")
    ap.add_argument("--particles", type=int, default=OptimizerCfg().particles)
    ap.add_argument("--steps", type=int, default=OptimizerCfg().max_steps)
    ap.add_argument("--budget-s", type=float, default=60.0)
    ap.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="where the batched planner's tensors live")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--start", default="park", choices=tuple(START_CONFIGS),
                    help="the arm's start configuration: park (where the system plans from) or home (Q_HOME)")
    ap.add_argument("--yaw", default="facing", choices=YAWS,
                    help="objects' yaw: facing (tags toward the cameras +-15 deg, as the lab and the sim set them "
                         "out; the default) or uniform (any yaw, so some tags face away from every camera)")
    ap.add_argument(
        "--step-timing", default="", help="also time optimiser steps for these particle counts, e.g. 256,512,1024"
    )
    ap.add_argument("--out", required=True)
    ap.add_argument("--merge", nargs="+", default=[], metavar="JSON",
                    help="summarise these earlier runs' trials as one (no planning)")
    a = ap.parse_args(argv)
    out = pathlib.Path(a.out)
    if a.merge:
        try:
            merged, merged_config = read_trials(a.merge, Trial)
        except (OSError, ValueError) as exc:
            ap.error(str(exc))
        budgets = {c.get("budget_s") for c in merged_config["merged_from"]}  # type: ignore[attr-defined]
        if len(budgets) != 1:
            ap.error(f"the runs have different budgets: {sorted(map(str, budgets))}")
        report(out, merged, merged_config, float(budgets.pop()))
        return 0
    if a.device == "cuda" and not torch.cuda.is_available():
        print("--device cuda: torch sees no CUDA device here", file=sys.stderr)
        return 2
    torch.set_num_threads(a.threads)
    tasks = a.tasks.split(",")
    planners = a.planners.split(",")
    for t in tasks:
        if t not in TASK_TOOLS:
            ap.error(f"unknown task {t!r}; tasks: {', '.join(TASK_TOOLS)}")
    for p in planners:
        if p not in PLANNERS:
            ap.error(f"unknown planner {p!r}; planners: {', '.join(PLANNERS)}")
    cfg = replace(OptimizerCfg(), particles=a.particles, max_steps=a.steps, device=a.device)
    try:
        seeds = parse_seeds(a.seeds)
    except ValueError as exc:
        ap.error(str(exc))
    timing = step_timing(tasks, [int(b) for b in a.step_timing.split(",")], a.device) if a.step_timing else {}
    # warm-up (imports, first-call allocations) so that the first trial is not charged for them
    w0 = time.perf_counter()
    q_start = START_CONFIGS[a.start]
    run_trial(tasks[0], "batched", 10_000, a.budget_s, cfg, q_start, a.yaw)
    warmup_s = time.perf_counter() - w0
    config: dict[str, object] = {"seeds": a.seeds, "particles": a.particles, "max_steps": a.steps,
                                  "budget_s": a.budget_s, "threads": a.threads, "device": a.device, "start": a.start,
                                  "yaw": a.yaw, "warmup_s": warmup_s, "step_ms": timing}
    trials: list[Trial] = []
    for task in tasks:
        for seed in seeds:
            for planner in planners:
                tr = run_trial(task, planner, seed, a.budget_s, cfg, q_start, a.yaw)
                trials.append(tr)
                print(
                    f"{task:9s} {planner:10s} seed {seed:3d} {tr.status:17s} {tr.time_s:7.2f} s  {tr.detail}",
                    file=sys.stderr,
                    flush=True,
                )
                write_partial(out, summarise_all(trials, a.budget_s), config, trials)
    report(out, trials, config, a.budget_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
