"""Table 8 of the paper: one sentence -> XDL -> reasoning -> planning -> execution, for long-horizon
workflows, through the executive's Algorithm 1, in one of two modes.

``--mode dry`` (default): EXECUTION IS KINEMATIC (services/executive/dryrun.py): each plan is taken as
done exactly (objects where the plan put them, the arm at its last point, pours exact, devices
recorded). Its "end-to-end" column is XDL generation and planning together.
``--mode sim``: the paper's execution column. The trial's scene is set out in the MuJoCo sim and the
run goes through perception on rendered frames, the planner and the skills on the stepped sim
(services/executive/simrun.py, bench/end_to_end_sim.py), checked on the sim's ground truth.

Per seed and workflow: a seeded random World State (the workflow's objects and 2 distractors in random
cells, bench/scenes_workflow.py), a random mounted tool and a random collision-free start configuration
(in the sim: that configuration with a bare flange, the tools racked), and a sentence drawn from
templates (several phrasings per operator, object ids written as ``beaker_A`` or ``beaker A``). The
generator is the llm service's core in-process (``--backend``, default the service's default, minilm).
Columns:
  XDL gen.: a validated protocol whose steps equal the workflow's intended steps;
  planning: no planner failure ended the run (dry: every step planned), given a validated protocol;
  execution (sim): the run succeeded and every ground-truth check of bench/end_to_end_sim.py held,
    given planning;
  end-to-end: all of them; a failure anywhere fails the trial (nothing is skipped).

    python bench/end_to_end.py --seeds 0-4 --out out/bench_end_to_end.json
    python bench/end_to_end.py --mode sim --seeds 0-9 --workflows "Move -> Transfer" --out out/e2e_sim.json
    python bench/end_to_end.py --seeds 0-0 --workflows "Move -> Transfer" --particles 64 --out /tmp/e.json
"""

from __future__ import annotations

import argparse
import math
import pathlib
import random
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from bench.common import markdown_table, parse_seeds, read_trials, write_partial
from bench.end_to_end_sim import SimOutcome, run_sim_trial
from bench.scenes_workflow import START_BASES, TOOLS, free_cells, inventory_of, put, robot_start
from schemas.executive import RunReport
from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from schemas.perception import WorldState
from services.executive.dryrun import DryRunLab, InProcessLanguage, InProcessPlanner
from services.executive.notebook import Notebook
from services.executive.workflow import Workflow
from services.llm.service import DEFAULT_BACKEND
from services.llm.xdl import parse
from services.planner.scenes import world_state

Draw = Callable[[random.Random, list[str]], tuple[str, Step]]
"""(rng, free cells for a Move) -> (a clause, the step it means)."""


def _id(oid: str, rng: random.Random) -> str:
    return oid if rng.random() < 0.6 else oid.replace("_", " ")


def _transfer(rng: random.Random, _: list[str]) -> tuple[str, Step]:
    ml = rng.choice((5, 8, 10, 12, 15))
    a, b = _id("beaker_A", rng), _id("flask_B", rng)
    t = rng.choice(("transfer {ml} mL from {a} to {b}", "pour {ml} mL of {a} into {b}",
                    "transfer {ml} ml of the liquid in {a} to {b}", "move {ml} mL from {a} into {b}"))
    return t.format(ml=ml, a=a, b=b), Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=float(ml))


def _stir(vessel: str) -> Draw:
    def draw(rng: random.Random, _: list[str]) -> tuple[str, Step]:
        s = rng.choice((10, 15, 20, 30))
        t = rng.choice(("stir {v} for {s} s", "stir {v} for {s} seconds", "mix {v} by stirring for {s} s"))
        return t.format(v=_id(vessel, rng), s=s), Stir(vessel=vessel, time_s=float(s))
    return draw


def _move(obj: str) -> Draw:
    def draw(rng: random.Random, free: list[str]) -> tuple[str, Step]:
        cell = rng.choice(free)
        free.remove(cell)
        t = rng.choice(("move {o} to {c}", "put {o} in {c}", "place {o} at {c}", "relocate {o} to cell {c}"))
        return t.format(o=_id(obj, rng), c=cell), Move(object=obj, place=cell)
    return draw


def _add(rng: random.Random, _: list[str]) -> tuple[str, Step]:
    ml = rng.choice((5, 10, 20))
    t = rng.choice(("add {ml} mL of water to {v}", "dispense {ml} mL of water into {v}", "add {ml} ml water to {v}"))
    return t.format(ml=ml, v=_id("flask_B", rng)), Add(vessel="flask_B", reagent="water", volume_ml=float(ml))


def _heat(rng: random.Random, _: list[str]) -> tuple[str, Step]:
    c, s = rng.choice((40, 50, 60)), rng.choice((30, 60))
    t = rng.choice(("heat {v} to {c} °C for {s} s", "warm {v} to {c} C for {s} seconds", "heat {v} at {c} °C for {s} s"))
    return t.format(v=_id("flask_A", rng), c=c, s=s), HeatChill(vessel="flask_A", temp_c=float(c), time_s=float(s))


def _clean(rng: random.Random, _: list[str]) -> tuple[str, Step]:
    t = rng.choice(("clean {v}", "wash {v} with water", "rinse out {v} with water"))
    solvent = None if t == "clean {v}" else "water"
    return t.format(v=_id("beaker_A", rng)), CleanVessel(vessel="beaker_A", solvent=solvent)


WORKFLOWS: dict[str, tuple[tuple[str, ...], tuple[Draw, ...]]] = {  # objects, clauses
    "Move -> Transfer": (("bottle_A", "beaker_A", "flask_B"), (_move("bottle_A"), _transfer)),
    "Transfer -> Stir -> Move": (("beaker_A", "flask_B"), (_transfer, _stir("flask_B"), _move("flask_B"))),
    "Move -> Transfer -> Stir": (("bottle_A", "beaker_A", "flask_B"), (_move("bottle_A"), _transfer, _stir("flask_B"))),
    "Add -> Stir": (("flask_B",), (_add, _stir("flask_B"))),
    "HeatChill -> Move": (("flask_A",), (_heat, _move("flask_A"))),
    "Transfer -> CleanVessel": (("beaker_A", "flask_B"), (_transfer, _clean)),
}
PAPER = {"Move -> Transfer": 100.0, "Transfer -> Stir -> Move": 96.67, "Move -> Transfer -> Stir": 96.67}
JOINERS = (", then ", ", and then ", ". Then ", "; after that, ", ". Next, ", ". ")
CONTENTS = {"beaker_A": (50.0, "water"), "flask_B": (20.0, "water"), "flask_A": (30.0, "water")}
DISTRACTORS = ("beaker_C", "flask_C", "tube_C", "bottle_C", "box_A")


def trial_setup(workflow: str, seed: int, start: str = "park"
                ) -> tuple[WorldState, str, tuple[float, ...], str, tuple[Step, ...]]:
    """(world, start tool, start joints, sentence, intended steps) of one seeded trial; the arm
    starts around ``START_BASES[start]``."""
    rng = random.Random(f"end_to_end:{workflow}:{seed}")
    names, draws = WORKFLOWS[workflow]
    objs: list = []
    for oid in (*names, *rng.sample(DISTRACTORS, 2)):
        objs.append(put(rng, oid, rng.choice(free_cells(objs)), oid in names, among=objs))
    world = world_state(tuple(objs), None)
    tool = rng.choice(TOOLS)
    q = robot_start(rng, world, tool, start=start)
    free = free_cells(objs)
    clauses, steps = zip(*(d(rng, free) for d in draws), strict=True)
    text = clauses[0]
    for c in clauses[1:]:
        j = rng.choice(JOINERS)
        text += j + (c[0].upper() + c[1:] if j == ". " else c)
    return world, tool, q, text, tuple(steps)


@dataclass
class Trial:
    workflow: str
    seed: int
    text: str
    xdl_ok: bool
    planning_ok: bool
    success: bool
    wall_s: float
    planning_time_s: float
    status: str
    error: str = ""
    failed_step: int | None = None
    plan_calls: list[dict[str, object]] = field(default_factory=list)
    mode: str = "dry"
    execution_ok: bool | None = None  # sim mode: the run succeeded and every ground-truth check held
    failed_checks: list[str] = field(default_factory=list)
    max_carry_tilt_deg: float | None = None
    sim_s: float | None = None
    pour_errors_g: list[float] = field(default_factory=list)
    scene_notes: list[str] = field(default_factory=list)


def _planner_failed(rep: RunReport) -> bool:
    """Whether a planner failure ended the run (a step's plan, or a rack move the skills planned)."""
    return rep.error is not None and (rep.error.code == "planning_failed" or rep.error.service == "planner")


def run_trial(workflow: str, seed: int, language: InProcessLanguage, particles: int, budget_s: float,
              mode: str = "dry", start: str = "park") -> Trial:
    world, tool, q, text, want = trial_setup(workflow, seed, start)
    t0 = time.perf_counter()
    sim: SimOutcome | None = None
    try:
        if mode == "sim":
            fills = {v: ml for v, (ml, _) in CONTENTS.items()}
            sim = run_sim_trial(world, q, text, want, fills, language, particles, budget_s, seed, f"{workflow}/{seed}")
            rep, calls = sim.report, sim.plan_calls
        else:
            lab = DryRunLab(world, q, tool=tool)  # type: ignore[arg-type]
            planner = InProcessPlanner(particles=particles, time_budget_s=budget_s)
            wf = Workflow(f"{workflow}/{seed}", language=language, perception=lab, planner=planner, skills=lab,
                          lab=Notebook(inventory_of(world, CONTENTS)), progress=lambda p: None)
            rep, calls = wf.run(text), planner.call_log()
    except Exception as exc:  # a bug must fail the trial loudly in the JSON, not vanish
        return Trial(workflow, seed, text, False, False, False, time.perf_counter() - t0, math.nan, "error",
                     f"{type(exc).__name__}: {exc}", mode=mode)
    wall = time.perf_counter() - t0
    got, issues = parse(rep.xdl) if rep.xdl else ([], [])
    started = any(s.status != "not_started" for s in rep.steps)
    xdl_ok = bool(rep.xdl) and not issues and tuple(got) == want and (started or rep.status == "succeeded")
    planned = started and not _planner_failed(rep) and (sim is not None or rep.status == "succeeded")
    err = rep.error.message if rep.error else "" if xdl_ok else f"XDL differs from the intended steps: {got}"
    tr = Trial(workflow, seed, text, xdl_ok, planned, xdl_ok and planned, wall,
               sum(s.planning_time_s for s in rep.steps), rep.status, err, rep.failed_step, calls, mode)
    if sim is not None:
        tr.execution_ok = planned and rep.status == "succeeded" and not sim.failed_checks
        tr.success = xdl_ok and tr.execution_ok
        tr.failed_checks, tr.max_carry_tilt_deg, tr.sim_s = sim.failed_checks, sim.max_carry_tilt_deg, sim.sim_s
        tr.pour_errors_g, tr.scene_notes = sim.pour_errors_g, sim.scene_notes
        if sim.failed_checks and not tr.error:
            tr.error = "; ".join(sim.failed_checks)
    return tr


def _rates(ts: list[Trial]) -> dict[str, float | int]:
    gen = [t for t in ts if t.xdl_ok]
    planned = [t for t in gen if t.planning_ok]
    out: dict[str, float | int] = {
        "n": len(ts), "xdl_success_rate": len(gen) / len(ts),
        "planning_success_rate": len(planned) / len(gen) if gen else math.nan,
        "success_rate": sum(t.success for t in ts) / len(ts),
        "mean_wall_s": statistics.fmean(t.wall_s for t in ts),
        "median_wall_s": statistics.median(t.wall_s for t in ts)}
    if any(t.mode == "sim" for t in ts):
        out["execution_success_rate"] = (sum(bool(t.execution_ok) for t in planned) / len(planned)
                                         if planned else math.nan)
        tilts = [t.max_carry_tilt_deg for t in ts if t.max_carry_tilt_deg is not None]
        out["max_carry_tilt_deg"] = max(tilts) if tilts else math.nan
        pours = [abs(e) for t in ts for e in t.pour_errors_g]
        out["pour_abs_err_g_max"] = max(pours) if pours else math.nan
        out["mean_sim_s"] = statistics.fmean(t.sim_s for t in ts if t.sim_s is not None) if ts else math.nan
    return out


def summary_of(trials: list[Trial]) -> dict[str, dict[str, float | int]]:
    out = {name: _rates([t for t in trials if t.workflow == name]) for name in dict.fromkeys(t.workflow for t in trials)}
    if trials:
        out["overall"] = _rates(trials)
    return out


def table(summary: dict[str, dict[str, float | int]]) -> str:
    sim = any("execution_success_rate" in v for v in summary.values())
    rows = []
    for w, s in summary.items():
        row = [w, s["n"], f"{100 * s['xdl_success_rate']:.1f}", f"{100 * s['planning_success_rate']:.1f}"]
        if sim:
            row += [f"{100 * s['execution_success_rate']:.1f}"]
        row += [f"{100 * s['success_rate']:.1f}", f"{s['mean_wall_s']:.1f}", f"{s['median_wall_s']:.1f}"]
        if sim:
            row += [f"{s['max_carry_tilt_deg']:.2f}", f"{s['pour_abs_err_g_max']:.3f}"]
        rows.append([*row, f"{PAPER[w]:.2f}" if w in PAPER else "—"])
    head = ["workflow", "n", "XDL gen. %", "planning % (of valid XDL)"]
    head += ["execution % (of planned)", "end-to-end %"] if sim else ["end-to-end (dry run) %"]
    head += ["wall s / trial", "median wall s"]
    head += ["worst carry tilt deg", "worst pour |error| g"] if sim else []
    return markdown_table([*head, "paper end-to-end %"], rows)


def plot(trials: list[Trial], path: pathlib.Path) -> str:
    """A PNG of per-trial wall times by workflow (failures marked); returns why not, if it could not."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not installed: per-trial times are in the JSON only"
    names = list(dict.fromkeys(t.workflow for t in trials))
    fig, ax = plt.subplots(figsize=(9, 4))
    for i, name in enumerate(names):
        for t in (t for t in trials if t.workflow == name):
            ax.scatter(i, t.wall_s, marker="o" if t.success else "x", color="tab:green" if t.success else "tab:red")
    ax.set_xticks(range(len(names)), names, rotation=15, fontsize=8)
    ax.set_ylabel("wall time per trial (s)")
    mode = "on the MuJoCo sim" if any(t.mode == "sim" for t in trials) else "kinematic dry run"
    ax.set_title(f"end-to-end, {mode} (o success, x failure)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return ""


def write(out: pathlib.Path, trials: list[Trial], config: dict[str, object]) -> None:
    write_partial(out, summary_of(trials), config, trials)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4", help="inclusive range A-B")
    ap.add_argument("--workflows", default=",".join(WORKFLOWS), help="comma-separated: " + ", ".join(WORKFLOWS))
    ap.add_argument("--backend", default=DEFAULT_BACKEND, help="generator backend (services/llm/generator.py)")
    ap.add_argument("--particles", type=int, default=0, help="0: the planner's default")
    ap.add_argument("--budget-s", type=float, default=60.0, help="per planner call, as the executive asks")
    ap.add_argument("--mode", choices=("dry", "sim"), default="dry",
                    help="dry: kinematic dry run; sim: execution on the MuJoCo sim (the paper's execution column)")
    ap.add_argument("--start", choices=tuple(START_BASES), default="park",
                    help="where the arm starts: park (the sim's reset, the default) or mixed (home or park, "
                         "even odds). From home a near-row object in the shoulder's sweep can shut the arm out "
                         "of the grid")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", required=True)
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="run nothing: summarise the trials of these earlier runs (say, one per core) into --out")
    a = ap.parse_args(argv)
    names = a.workflows.split(",")
    for n in names:
        if n not in WORKFLOWS:
            ap.error(f"unknown workflow {n!r}; workflows: {', '.join(WORKFLOWS)}")
    torch.set_num_threads(a.threads)
    out = pathlib.Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    language = InProcessLanguage(backend=a.backend) if not a.merge else None
    config = {"seeds": a.seeds, "backend": a.backend, "particles": a.particles, "budget_s": a.budget_s,
              "threads": a.threads, "mode": a.mode, "start": a.start,
              "execution": "kinematic dry run (services/executive/dryrun.py), not the sim" if a.mode == "dry" else
              "the MuJoCo sim, stepped in-process (services/executive/simrun.py)"}
    trials: list[Trial] = []
    if a.merge:
        trials, config = read_trials(a.merge, Trial)
        write(out, trials, config)
    for seed in parse_seeds(a.seeds) if not a.merge else ():
        for name in names:
            assert language is not None
            tr = run_trial(name, seed, language, a.particles, a.budget_s, a.mode, a.start)
            trials.append(tr)
            write(out, trials, config)
            print(f"{name:25s} seed {seed:3d} xdl={tr.xdl_ok!s:5s} ok={tr.success!s:5s} {tr.wall_s:6.1f} s  "
                  f"{tr.text!r} {tr.error}", file=sys.stderr, flush=True)
    why = plot(trials, out.with_suffix(".png"))
    sim = any(t.mode == "sim" for t in trials)
    print("### End-to-end workflows (Table 8), " + ("executed on the MuJoCo sim\n" if sim else
          "planning level: execution is a KINEMATIC DRY RUN, not the sim (--mode sim executes)\n"))
    print(table(summary_of(trials)))
    print(f"\n(wrote {out}" + (f"; {why})" if why else f" and {out.with_suffix('.png')})"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
