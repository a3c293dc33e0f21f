"""Pouring benchmark: the adaptive pouring controller over targets, viscosities and sensor settings.

    python bench/pouring.py --seeds 1-3 --out out/bench_pouring.json
    python bench/pouring.py --seeds 3-3 --targets 1,10 --settings nominal --out /tmp/quick.json

Each trial pours one target (mL) of one reagent from a beaker into a flask on the scale, with
one sensor setting (scale noise std, transport latency), through ``bench.pour_plant`` (the sim's
liquid and scale models and perception's filter, without the arm). A time-out counts as a
failure with its full shortfall as the error. JSON ``summary``: ``abs_err_g_median``,
``abs_err_g_max``, ``spill_g_max``, ``overshoot_g_max``, ``within_0_2_g`` (fraction), ``timeouts``,
``pour_s_median`` and ``pour_s_max`` (sim seconds per pour, from the first tilt to the report,
top-ups and the final settling included). Seeds 1-2 are the reported test seeds; tune on 3 and up.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import parse_seeds, percentile, write_report  # noqa: E402
from bench.pour_plant import run_pour  # noqa: E402
from models import load_reagents  # noqa: E402

SETTINGS = {
    "nominal": (0.004, 0.05),
    "noisy": (0.010, 0.05),
    "laggy": (0.004, 0.15),
    "stress": (0.020, 0.15),
}
"""name -> (scale noise std g, extra transport latency s); nominal is the sim's default scale."""
TOLERANCE_G = 0.2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-2")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "out" / "bench_pouring.json")
    ap.add_argument("--targets", default="1,2,5,10,15,20", help="mL")
    ap.add_argument("--reagents", default="water,glycerol_50,glycerol_80")
    ap.add_argument("--settings", default=",".join(SETTINGS), help=f"of {', '.join(SETTINGS)}")
    args = ap.parse_args(argv)
    targets = [float(x) for x in args.targets.split(",")]
    reagents = args.reagents.split(",")
    settings = args.settings.split(",")
    for s in settings:
        if s not in SETTINGS:
            ap.error(f"unknown setting {s!r}; settings: {', '.join(SETTINGS)}")
    for r in reagents:
        load_reagents().get(r)
    trials = []
    t_start = time.perf_counter()
    for seed in parse_seeds(args.seeds):
        for setting in settings:
            noise, latency = SETTINGS[setting]
            for reagent in reagents:
                for ml in targets:
                    tr = run_pour(ml, reagent, seed=seed, noise_g=noise, latency_s=latency)
                    err = tr.error_g if not tr.timed_out else -tr.target_g + max(tr.poured_g, 0.0)
                    trials.append({"seed": seed, "setting": setting, "reagent": reagent, "target_ml": ml,
                                   "target_g": tr.target_g, "poured_g": tr.poured_g, "error_g": err,
                                   "overshoot_g": tr.overshoot_g, "spill_g": tr.spill_g, "duration_s": tr.duration_s,
                                   "max_tilt_deg": tr.max_tilt_deg, "timed_out": tr.timed_out})
    wall = time.perf_counter() - t_start
    errs = [abs(t["error_g"]) for t in trials]
    summary = {
        "n": len(trials),
        "abs_err_g_median": statistics.median(errs),
        "abs_err_g_p95": percentile(errs, 95),
        "abs_err_g_max": max(errs),
        "overshoot_g_max": max(t["overshoot_g"] for t in trials),
        "spill_g_max": max(t["spill_g"] for t in trials),
        "within_0_2_g": sum(e <= TOLERANCE_G for e in errs) / len(errs),
        "timeouts": sum(t["timed_out"] for t in trials),
        "pour_s_median": statistics.median(t["duration_s"] for t in trials),
        "pour_s_max": max(t["duration_s"] for t in trials),
    }
    rows = []
    for setting in settings:
        for reagent in reagents:
            sel = [t for t in trials if t["setting"] == setting and t["reagent"] == reagent]
            e = [abs(t["error_g"]) for t in sel]
            rows.append([setting, reagent, len(sel), f"{statistics.median(e):.3f}", f"{max(e):.3f}",
                         f"{max(t['overshoot_g'] for t in sel):+.3f}", f"{max(t['spill_g'] for t in sel):.3f}",
                         f"{sum(x <= TOLERANCE_G for x in e)}/{len(e)}", sum(t["timed_out"] for t in sel),
                         f"{statistics.median(t['duration_s'] for t in sel):.1f}",
                         f"{max(t['duration_s'] for t in sel):.1f}"])
    rows.append(["all", "all", summary["n"], f"{summary['abs_err_g_median']:.3f}", f"{summary['abs_err_g_max']:.3f}",
                 f"{summary['overshoot_g_max']:+.3f}", f"{summary['spill_g_max']:.3f}",
                 f"{sum(e <= TOLERANCE_G for e in errs)}/{len(errs)}", summary["timeouts"],
                 f"{summary['pour_s_median']:.1f}", f"{summary['pour_s_max']:.1f}"])
    write_report(args.out, summary=summary, trials=trials, settings={k: SETTINGS[k] for k in settings},
                 header=["sensor", "reagent", "n", "|err| median g", "|err| max g", "overshoot max g", "spill max g",
                         "within 0.2 g", "time-outs", "pour s median", "pour s max"], rows=rows,
                 title=f"pouring, targets {args.targets} mL, seeds {args.seeds} ({wall:.0f} s wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
