"""Table 7 of the paper at the planning level: does context-aware rearrangement keep a two-step
sequence plannable where no rearrangement or random rearrangement does not?

Each trial runs the executive's Algorithm 1 (``services/executive/workflow.py``) in-process on the
kinematic dry-run lab (``services/executive/dryrun.py``): the real validator, Action Reasoner and
planner; execution takes each plan as done (objects where the plan put them, the arm at its last
point). Nothing is simulated, so "completion" means every step, rearrangements included, was planned.

Sequences:
  Transfer -> Stir: transfer 10 mL beaker_A -> flask_B, then stir flask_B (carried onto the stirrer);
  Stir -> Transfer: stir flask_A (carried onto the stirrer), then transfer 10 mL beaker_A -> flask_B.
A Transfer pours on the scale: the executive carries flask_B there first when it stands elsewhere.
Scenes (``--scenes``, bench/scenes_workflow.py for the congestion):
  blocked (the default): obstacles the workflow cannot proceed without moving, as the paper's Table 7
    scenes are. flask_B, beaker_A (and flask_A) in seeded random cells, flask_B never on the scale;
    an obstacle standing on the scale, where the Transfer must weigh flask_B; in Transfer -> Stir
    also one on the stirrer, where the Stir must put flask_B down (Stir -> Transfer is the paper's
    control: its first step is not blocked so). Each is a beaker, flask, bottle or box (flask_B
    fits on the scale beside a tube). No plan can put a vessel down where one of those stands
    (tests/executive/test_benches.py checks it with the planner's feasibility test), so without
    rearrangement the Transfer (and the Stir of Transfer -> Stir) cannot be done. Then the
    congestion of the congested scenes, up to ``--obstacles`` more;
  congested: no obstacle on the equipment, flask_B on the scale; obstacles first in a cell that
    step 1 needs clear and one in a cell that step 2 needs clear (by the reasoner's own blocking
    criterion), then random cells. The planner plans around almost all of them, rearranged or not.
Both: up to ``--obstacles`` obstacles in grid cells, leaving 3 cells free (blocked: 3 more than the
obstacles on the equipment, which must go to grid cells: 5 in Transfer -> Stir, 4 in Stir ->
Transfer); a scene where the reasoner finds no free cell for a flagged obstacle is drawn again
(same seed stream).
Conditions, applied to the reasoner's reply at every step (its main and auxiliary tools are kept, so
tool selection is the same in all three):
  none: no rearrangement, even when the reasoner asks for one;
  random: the obstacles the reasoner flags go to a seeded random free cell that clears the current
    step (the reasoner's blocking test), ignoring the next procedure (a cell the executive marks
    unavailable, one no plan of a Move reached, is not drawn);
  context: the reasoner's own destinations (zone or edge cell chosen with the next procedure).
The arm starts at park (``--start``): where the sim resets and where the executive leaves it after
every step. From home, on the other shoulder branch, an object of the near row that stands inside
the circle the shoulder housing sweeps (services/planner/README.md) blocks the first plan's j1
rotation whatever the rearrangement does.
Step 1 success: the first step (its rearrangements included) was planned; completion: both were. A
planner failure or time-out fails the trial; nothing is skipped. Planning time: the executive's
per-step planning time summed over the trial (every attempt, failures included; parks excluded).

    python bench/rearrangement.py --seeds 0-4 --out out/bench_rearrangement.json
    python bench/rearrangement.py --seeds 0-0 --particles 64 --budget-s 20 --out /tmp/r.json
    python bench/rearrangement.py --scenes congested --seeds 0-4 --out out/bench_rearrangement_congested.json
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

import msgspec
import torch

from bench.common import markdown_table, parse_seeds, read_trials, write_partial
from bench.scenes_workflow import OBSTACLE_POOL, blocking_cells, congest, free_cells, inventory_of, put
from models import load_layout
from schemas.llm import (
    GenerateReply,
    InventoryItem,
    ReasonReply,
    ReasonRequest,
    Step,
    Stir,
    Transfer,
    ValidateReply,
    XdlProtocol,
)
from schemas.perception import ObjectState, WorldState
from services.executive.dryrun import DryRunLab, InProcessLanguage, InProcessPlanner
from services.executive.notebook import Notebook
from services.executive.steps import layout_of
from services.executive.workflow import Workflow
from services.llm.reasoner import Reasoner, ReasonError
from services.llm.xdl import render
from services.planner.scenes import START_CONFIGS, world_state

SEQUENCES: dict[str, tuple[Step, ...]] = {
    "Transfer -> Stir": (Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=10.0),
                         Stir(vessel="flask_B", time_s=10.0)),
    "Stir -> Transfer": (Stir(vessel="flask_A", time_s=10.0),
                         Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=10.0)),
}
CONDITIONS = ("none", "random", "context")
PAPER = {  # Table 7 (30 trials each): step 1 success %, sequence completion %
    ("Transfer -> Stir", "none"): (0.0, 0.0), ("Transfer -> Stir", "random"): (60.0, 50.0),
    ("Transfer -> Stir", "context"): (96.67, 96.67), ("Stir -> Transfer", "none"): (100.0, 13.33),
    ("Stir -> Transfer", "random"): (100.0, 40.0), ("Stir -> Transfer", "context"): (100.0, 83.33),
}
CONTENTS = {"beaker_A": (50.0, "water"), "flask_B": (20.0, "water"), "flask_A": (30.0, "water")}
MIN_FREE = 3
REDRAWS = 50
ON_EQUIPMENT: dict[str, tuple[str, ...]] = {"Transfer -> Stir": ("scale", "stirrer"), "Stir -> Transfer": ("scale",)}
"""The equipment a blocked scene of each sequence sets an obstacle on (module docstring)."""
NARROW = ("tube_",)
"""Obstacles too narrow to block a station: flask_B fits on the scale's top beside a 28 mm tube (the
feasibility test finds clear places), never beside a beaker, flask, bottle or box."""


def _vessels(sequence: str) -> tuple[str, ...]:
    return ("beaker_A", "flask_A") if sequence.startswith("Stir") else ("beaker_A",)


def _congested(rng: random.Random, sequence: str, n_obstacles: int) -> list[ObjectState]:
    objs = [put(rng, "flask_B", "G5", True)]
    for oid in _vessels(sequence):
        objs.append(put(rng, oid, rng.choice(free_cells(objs)), True, among=objs))
    return congest(rng, objs, SEQUENCES[sequence], n_obstacles, MIN_FREE)


def _blocked(rng: random.Random, sequence: str, n_obstacles: int) -> list[ObjectState]:
    objs: list[ObjectState] = []
    for oid in ("flask_B", *_vessels(sequence)):  # free_cells holds no equipment cell: never on the scale
        objs.append(put(rng, oid, rng.choice(free_cells(objs)), True, among=objs))
    pool = list(OBSTACLE_POOL)
    rng.shuffle(pool)
    equipment = load_layout().equipment
    for station in ON_EQUIPMENT[sequence]:
        oid = next(p for p in reversed(pool) if not p.startswith(NARROW))
        pool.remove(oid)
        objs.append(put(rng, oid, equipment[station].cell, among=objs))
    # a cell more free for each obstacle on the equipment: each must be moved to a grid cell
    return congest(rng, objs, SEQUENCES[sequence], n_obstacles, MIN_FREE + len(ON_EQUIPMENT[sequence]))


SCENES: dict[str, Callable[[random.Random, str, int], list[ObjectState]]] = {"blocked": _blocked,
                                                                              "congested": _congested}
"""``--scenes`` -> the generator of a sequence's objects (module docstring)."""


def scene(sequence: str, seed: int, n_obstacles: int, kind: str = "blocked") -> tuple[WorldState, tuple[InventoryItem, ...]]:
    """The seeded World State of a sequence (module docstring) for scenes of ``kind`` (SCENES) and its
    notebook. Raises KeyError listing the kinds for an unknown one."""
    if kind not in SCENES:
        raise KeyError(f"unknown scene kind {kind!r}; kinds: {', '.join(SCENES)}")
    rng = random.Random(f"rearrangement:{sequence}:{seed}")
    steps = SEQUENCES[sequence]
    for _ in range(REDRAWS):
        try:  # a scene with an object that fits nowhere, or no free cell for a flagged obstacle, is drawn again
            world = world_state(tuple(SCENES[kind](rng, sequence, n_obstacles)), None)
            Reasoner().reason(ReasonRequest(current=steps[0], next=steps[1], objects=layout_of(world)))
        except (ReasonError, ValueError):
            continue
        return world, inventory_of(world, CONTENTS)
    raise RuntimeError(f"{sequence} seed {seed}: no scene with room for the rearrangements in {REDRAWS} draws")


@dataclass
class ConditionLanguage:
    """The real validator and reasoner with the reasoner's rearrangements changed per ``condition``;
    ``generate`` renders the fixed ``steps`` (this benchmark measures planning, not parsing)."""

    inner: InProcessLanguage
    steps: tuple[Step, ...]
    condition: str
    rng: random.Random
    decisions: list[ReasonReply] = field(default_factory=list)

    def generate(self, text: str, inventory: tuple[InventoryItem, ...]) -> GenerateReply:
        return GenerateReply(protocol=XdlProtocol(xdl=render(self.steps, inventory), steps=self.steps),
                             backend="fixed", rounds=1)

    def validate(self, xdl: str, inventory: tuple[InventoryItem, ...]) -> ValidateReply:
        return self.inner.validate(xdl, inventory)

    def reason(self, request: ReasonRequest) -> ReasonReply:
        reply = self.inner.reason(request)
        if self.condition == "none":
            reply = msgspec.structs.replace(reply, rearrange=False, aux_tool=None, target_cell=None, rearrangements=())
        elif self.condition == "random" and reply.rearrangements:
            reply = self._randomise(request, reply)
        self.decisions.append(reply)
        return reply

    def _randomise(self, request: ReasonRequest, reply: ReasonReply) -> ReasonReply:
        layout = list(request.objects)
        moved = []
        for r in reply.rearrangements:
            rest = [o for o in layout if o.id != r.object_id]
            me = next(o for o in layout if o.id == r.object_id)
            taken = {o.cell for o in rest}
            free = [c for c in free_cells(()) if c not in taken and c not in request.unavailable_cells]
            clear = [c for c in free if c not in blocking_cells(request.current, rest, r.object_id, [c])]
            cell = self.rng.choice(clear or free)
            moved.append(msgspec.structs.replace(r, target_cell=cell, reason=r.reason + " (random destination)"))
            layout = [*rest, msgspec.structs.replace(me, cell=cell, position_m=None)]
        return msgspec.structs.replace(reply, target_cell=moved[0].target_cell, rearrangements=tuple(moved))


@dataclass
class Trial:
    sequence: str
    condition: str
    seed: int
    status: str  # succeeded | failed | timeout | error
    step1_ok: bool
    completed: bool
    planning_time_s: float
    wall_s: float
    rearrangements: list[int]
    error: str = ""
    plan_calls: list[dict[str, object]] = field(default_factory=list)


def run_trial(sequence: str, condition: str, seed: int, particles: int, budget_s: float, n_obstacles: int,
              start: str = "park", scenes: str = "blocked") -> Trial:
    world, inventory = scene(sequence, seed, n_obstacles, scenes)
    lab = DryRunLab(world, START_CONFIGS[start], tool=None)
    planner = InProcessPlanner(particles=particles, time_budget_s=budget_s)
    lang = ConditionLanguage(InProcessLanguage(), SEQUENCES[sequence], condition,
                             random.Random(f"random-destinations:{sequence}:{seed}"))
    wf = Workflow(f"{sequence}/{condition}/{seed}", language=lang, perception=lab, planner=planner, skills=lab,
                  lab=Notebook(inventory), progress=lambda p: None)
    t0 = time.perf_counter()
    try:
        rep = wf.run(sequence)
    except Exception as exc:  # a bug must fail the trial loudly in the JSON, not vanish
        return Trial(sequence, condition, seed, "error", False, False, math.nan, time.perf_counter() - t0, [],
                     f"{type(exc).__name__}: {exc}")
    calls = planner.call_log()
    err = rep.error.message if rep.error else ""
    status = rep.status if rep.status == "succeeded" else "timeout" if "no plan within" in err else "failed"
    return Trial(sequence, condition, seed, status, rep.steps[0].status == "succeeded", rep.status == "succeeded",
                 sum(s.planning_time_s for s in rep.steps), time.perf_counter() - t0,
                 [len(s.rearrangements) for s in rep.steps], err, calls)


def summarise(trials: list[Trial]) -> dict[str, float | int]:
    n = len(trials)
    pt = [t.planning_time_s for t in trials if not math.isnan(t.planning_time_s)]
    return {"n": n,
            "step1_success_rate": sum(t.step1_ok for t in trials) / n if n else math.nan,
            "completion_rate": sum(t.completed for t in trials) / n if n else math.nan,
            "timeout_rate": sum(t.status == "timeout" for t in trials) / n if n else math.nan,
            "mean_planning_time_s": statistics.fmean(pt) if pt else math.nan,
            "mean_rearrangements": statistics.fmean(sum(t.rearrangements) for t in trials) if n else math.nan}


def summary_of(trials: list[Trial]) -> dict[str, dict[str, dict[str, float | int]]]:
    out: dict[str, dict[str, dict[str, float | int]]] = {}
    for t in trials:
        out.setdefault(t.sequence, {}).setdefault(t.condition, {})
    for seq, per in out.items():
        for cond in per:
            per[cond] = summarise([t for t in trials if t.sequence == seq and t.condition == cond])
    return out


def table(summary: dict[str, dict[str, dict[str, float | int]]]) -> str:
    rows = []
    for seq, per in summary.items():
        for cond, s in per.items():
            p1, pc = PAPER[(seq, cond)]
            rows.append([seq, cond, s["n"], f"{100 * s['step1_success_rate']:.1f}", f"{100 * s['completion_rate']:.1f}",
                         f"{100 * s['timeout_rate']:.1f}", f"{s['mean_planning_time_s']:.1f}",
                         f"{s['mean_rearrangements']:.1f}", f"{p1:.2f}", f"{pc:.2f}"])
    return markdown_table(["sequence", "condition", "n", "step 1 success %", "completion %", "time-out %",
                           "planning time (s)", "rearrangements / trial", "paper step 1 %", "paper completion %"], rows)


def write(out: pathlib.Path, trials: list[Trial], config: dict[str, object]) -> None:
    write_partial(out, summary_of(trials), config, trials)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4", help="inclusive range A-B")
    ap.add_argument("--sequences", default=",".join(SEQUENCES), help="comma-separated: " + ", ".join(SEQUENCES))
    ap.add_argument("--conditions", default=",".join(CONDITIONS))
    ap.add_argument("--particles", type=int, default=0, help="0: the planner's default")
    ap.add_argument("--budget-s", type=float, default=60.0, help="per planner call, as the executive asks")
    ap.add_argument("--obstacles", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--start", choices=tuple(START_CONFIGS), default="park",
                    help="where the arm starts: park (where the sim resets and the executive leaves it after every "
                    "step, the default) or home (the other shoulder branch)")
    ap.add_argument("--scenes", choices=tuple(SCENES), default="blocked",
                    help="blocked: obstacles on the scale (and the stirrer) that the workflow cannot proceed without "
                    "moving (the default); congested: obstacles where the reasoner's footprint test wants room, which "
                    "the planner mostly plans around")
    ap.add_argument("--out", required=True)
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="run nothing: summarise the trials of these earlier runs (say, one per core) into --out")
    a = ap.parse_args(argv)
    seqs, conds = a.sequences.split(","), a.conditions.split(",")
    for s in seqs:
        if s not in SEQUENCES:
            ap.error(f"unknown sequence {s!r}; sequences: {', '.join(SEQUENCES)}")
    for c in conds:
        if c not in CONDITIONS:
            ap.error(f"unknown condition {c!r}; conditions: {', '.join(CONDITIONS)}")
    torch.set_num_threads(a.threads)
    out = pathlib.Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    config = {"seeds": a.seeds, "particles": a.particles, "budget_s": a.budget_s, "obstacles": a.obstacles,
              "threads": a.threads, "start": a.start, "scenes": a.scenes,
              "execution": "kinematic dry run (services/executive/dryrun.py)"}
    trials: list[Trial] = []
    if a.merge:
        trials, config = read_trials(a.merge, Trial)
        write(out, trials, config)
    for seed in parse_seeds(a.seeds) if not a.merge else ():
        for seq in seqs:
            for cond in conds:
                tr = run_trial(seq, cond, seed, a.particles, a.budget_s, a.obstacles, a.start, a.scenes)
                trials.append(tr)
                write(out, trials, config)
                print(f"{seq:17s} {cond:8s} seed {seed:3d} {tr.status:9s} step1={tr.step1_ok!s:5s} "
                      f"plan {tr.planning_time_s:6.1f} s wall {tr.wall_s:6.1f} s rearr {tr.rearrangements} {tr.error}",
                      file=sys.stderr, flush=True)
    print("### Rearrangement strategies (Table 7), planning level: kinematic dry run, no execution physics\n")
    print(table(summary_of(trials)))
    print(f"\n(wrote {out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
