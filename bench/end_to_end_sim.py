"""Table 8's execution column: one trial of ``bench/end_to_end.py --mode sim`` on the MuJoCo sim.

The trial's seeded scene (the same objects, cells and yaws as the dry run's) is set out in the sim,
every other object of the lab on its storage slots; the arm starts at the trial's configuration with
a bare flange (every tool in the rack: the dry run's random start tool has no place in a sim whose
tools start racked). The run is ``services/executive/simrun.py``: perception on rendered frames,
the planner at the executive's carry bound, the skills on the stepped sim.

Execution is checked on the sim's ground truth after each step (a snapshot is taken when the next
step's first progress event comes, and at the end):
  Move: the object stands in its cell;  Transfer: the receiver gained volume x density within
  POUR_TOLERANCE_G;  Add: the vessel gained the reagent's mass within ADD_TOLERANCE_G;  Stir: the
  vessel sat on the turning plate for the time asked, less STIR_SLACK_S;  HeatChill: the vessel
  is within HEAT_TOLERANCE_C of the setpoint when the step ends;  CleanVessel: it is empty;
and over the run: nothing spilled, and no carried vessel tilted beyond 5 degrees. A trial object
whose tag faces neither camera once the scene is set out is noted (``scene_notes``), not failed:
it fails the trial where it makes the run fail (perception cannot ground it, or the arm hits it).
"""

from __future__ import annotations

import math
import pathlib
import tempfile
from dataclasses import dataclass, field

import numpy as np

from models import load_layout, load_reagents
from schemas.executive import RunProgress, RunReport
from schemas.llm import Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from schemas.perception import WorldState
from schemas.planner import CARRY_TILT_LIMIT_DEG
from schemas.sim import VesselContents
from services.executive.adapters import PLANNED_CARRY_TILT_DEG
from services.executive.dryrun import InProcessLanguage, InProcessPlanner
from services.executive.simrun import sim_workflow
from services.sim.placement import Placement, plan_with
from services.skills.lab_stepped import SteppedLab

POUR_TOLERANCE_G = 0.2
ADD_TOLERANCE_G = 0.2
STIR_SLACK_S = 0.5
HEAT_TOLERANCE_C = 2.0


def yaw_of(quat_wxyz: tuple[float, float, float, float]) -> float:
    w, x, y, z = quat_wxyz
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass
class Snapshot:
    cells: dict[str, str | None]
    contents: VesselContents


@dataclass
class SimOutcome:
    """What the sim run did: the report, its planner calls, the checks that failed, the worst carry
    tilt, sim seconds, the pours' errors, and notes on the scene (a tag that faces neither camera)."""

    report: RunReport
    plan_calls: list[dict[str, object]] = field(default_factory=list)
    failed_checks: list[str] = field(default_factory=list)
    max_carry_tilt_deg: float = 0.0
    sim_s: float = 0.0
    pour_errors_g: list[float] = field(default_factory=list)
    scene_notes: list[str] = field(default_factory=list)


def _snapshot(lab: SteppedLab) -> Snapshot:
    grid = load_layout().grid
    cells = {p.object_id: grid.cell_at(p.T_base_obj.position_m[0], p.T_base_obj.position_m[1])
             for p in lab.sim.poses().objects}
    return Snapshot(cells, lab.sim.contents())


def check_step(step: Step, before: Snapshot, after: Snapshot, lab: SteppedLab) -> str:
    """'' when the sim's ground truth shows ``step`` done; otherwise what is wrong."""
    def content(s: Snapshot, v: str) -> tuple[float, float, float]:
        c = next(c for c in s.contents.vessels if c.object_id == v)
        return c.mass_g, c.volume_ml, c.temp_c

    match step:
        case Move(object=o, place=cell):
            at = after.cells.get(o)
            return "" if at == cell else f"Move: {o} stands in {at}, not {cell}"
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=ml):
            gain = content(after, b)[0] - content(before, b)[0]
            reagent = next(i.reagent for i in lab.sim.manifest().items if i.id == a)
            want = ml * load_reagents().get(reagent or "water").density_g_ml
            return "" if abs(gain - want) <= POUR_TOLERANCE_G else f"Transfer: {b} gained {gain:.2f} g, not {want:.2f} g"
        case Add(vessel=v, reagent=r, volume_ml=ml):
            gain = content(after, v)[0] - content(before, v)[0]
            want = ml * load_reagents().get(r).density_g_ml
            return "" if abs(gain - want) <= ADD_TOLERANCE_G else f"Add: {v} gained {gain:.2f} g, not {want:.2f} g"
        case Stir(vessel=v, time_s=t):
            stirred = lab.watch.stirred_s.get(v, 0.0)
            return "" if stirred >= (t or 0.0) - STIR_SLACK_S else f"Stir: {v} was stirred {stirred:.1f} s of {t:g} s"
        case HeatChill(vessel=v, temp_c=c):
            temp = content(after, v)[2]
            return "" if abs(temp - c) <= HEAT_TOLERANCE_C else f"HeatChill: {v} is at {temp:.1f} C, not {c:g} C"
        case CleanVessel(vessel=v):
            left = content(after, v)[1]
            return "" if left <= 1e-6 else f"CleanVessel: {v} still holds {left:.2f} mL"
    return f"no ground-truth check for {type(step).__name__}"


def run_sim_trial(world: WorldState, q: tuple[float, ...], text: str, want: tuple[Step, ...],
                  contents_ml: dict[str, float], language: InProcessLanguage, particles: int, budget_s: float,
                  seed: int, run_id: str) -> SimOutcome:
    """Set the trial's scene out in a fresh sim, run ``text`` through Algorithm 1 on it, check ``want``
    against the ground truth. Raises nothing for a failed run: the outcome says what failed."""
    placements = tuple(Placement(o.id, o.pose.position_m[0], o.pose.position_m[1], yaw_of(o.pose.quat_wxyz), o.cell)
                       for o in world.objects)
    planner = InProcessPlanner(particles=particles, time_budget_s=budget_s, max_tilt_deg=PLANNED_CARRY_TILT_DEG)
    plan = plan_with(placements, tuple(q), contents_ml, np.random.default_rng([8, seed]))
    with tempfile.TemporaryDirectory(prefix="autochem-sim-") as tmp:
        lab = SteppedLab(calibration=pathlib.Path(tmp) / "calibration.json", plan=plan, plan_budget_s=budget_s,
                         particles=particles)
        try:
            hidden = [o for o in lab.sim.tags_hidden() if o in {p.object_id for p in placements}]
            snaps: dict[int, Snapshot] = {}

            def progress(p: RunProgress) -> None:
                if p.step >= 1 and p.step not in snaps:
                    snaps[p.step] = _snapshot(lab)

            report = sim_workflow(run_id, lab, language, planner, progress).run(text)
            end = _snapshot(lab)
            pours = [s.pour.error_g for s in report.steps if s.pour is not None]
            out = SimOutcome(report, planner.call_log(), max_carry_tilt_deg=round(lab.watch.max_carry_tilt_deg, 3),
                             sim_s=round(lab.now_s(), 2), pour_errors_g=pours)
            if hidden:  # noted, not failed: it fails the trial only where it made the run fail
                out.scene_notes.append(f"the tag of {', '.join(hidden)} faces neither camera")
            if report.status == "succeeded":
                for k, step in enumerate(want, start=1):
                    after = snaps.get(k + 1, end)
                    if k in snaps and (why := check_step(step, snaps[k], after, lab)):
                        out.failed_checks.append(why)
            if end.contents.spilled_ml > 0:
                out.failed_checks.append(f"spilled {end.contents.spilled_ml:.3f} mL")
            if lab.watch.max_carry_tilt_deg > CARRY_TILT_LIMIT_DEG:
                out.failed_checks.append(f"carry tilt: {lab.watch.worst}")
            return out
        finally:
            lab.close()
