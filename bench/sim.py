"""Sim core benchmark: physics steps per second, render time per frame per camera, real-time factor.

    python bench/sim.py --seeds 0-4 --out /tmp/sim_bench.json

Each seed: reset (random scene, redrawn until every tag is visible), 2 s of sim time with the
arm tracking a joint trajectory (physics and devices), the same again while rendering both
cameras at their rate, then 5 timed renders per camera. A seed that raises counts as a failure.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from schemas.sim import JointTrajectory  # noqa: E402
from services.sim.lab import TIMESTEP_S, Lab  # noqa: E402


def parse_seeds(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def run_seed(lab: Lab, seed: int, sim_s: float, renders: int) -> dict[str, float]:
    t0 = time.perf_counter()
    lab.reset(seed)
    reset_s = time.perf_counter() - t0
    q0 = np.array(lab.joint_states().position_rad)
    q1 = q0 + np.array([0.4, 0.2, -0.2, 0.3, 0.2, 0.5])
    lab.execute_trajectory(JointTrajectory(t_s=(0.0, sim_s), q_rad=(tuple(q0), tuple(q1))))
    n = round(sim_s / TIMESTEP_S)
    t0 = time.perf_counter()
    lab.step(n)
    wall = time.perf_counter() - t0
    out = {
        "reset_s": reset_s,
        "reset_draws": float(lab.draws),
        "steps_per_s": n / wall,
        "real_time_factor": sim_s / wall,
    }
    # The same motion again while rendering both cameras at their published rate (sim time).
    lab.execute_trajectory(JointTrajectory(t_s=(0.0, sim_s), q_rad=(tuple(q1), tuple(q0))))
    per_frame = max(1, round(1.0 / (lab.camera_rate_hz * TIMESTEP_S)))
    t0 = time.perf_counter()
    for _ in range(n // per_frame):
        lab.step(per_frame)
        for cam in lab.scene.cameras:
            lab.render(cam)
    out["real_time_factor_with_cameras"] = sim_s / (time.perf_counter() - t0)
    for cam in lab.scene.cameras:
        times = []
        for _ in range(renders):
            t0 = time.perf_counter()
            lab.render(cam)
            times.append(time.perf_counter() - t0)
        out[f"render_ms_{cam}"] = 1000 * statistics.median(times)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--out", default="sim_bench.json")
    ap.add_argument("--sim-s", type=float, default=2.0)
    ap.add_argument("--renders", type=int, default=5)
    args = ap.parse_args()
    lab = Lab()
    lab.render("cam1")  # renderer start-up is not a per-frame cost
    rows: list[dict[str, float]] = []
    failures: list[dict[str, object]] = []
    for seed in parse_seeds(args.seeds):
        try:
            rows.append({"seed": seed, **run_seed(lab, seed, args.sim_s, args.renders)})
        except Exception as e:  # a failed seed is counted, never skipped
            failures.append({"seed": seed, "error": f"{type(e).__name__}: {e}"})
    keys = [k for k in rows[0] if k != "seed"] if rows else []
    summary = {k: statistics.median(r[k] for r in rows) for k in keys}
    summary.update(
        n_seeds=len(rows) + len(failures),
        failures=len(failures),
        width_px=lab.intrinsics.width_px,
        camera_rate_hz=lab.camera_rate_hz,
        height_px=lab.intrinsics.height_px,
        timestep_s=TIMESTEP_S,
        cpu_count=os.cpu_count() or 0,
    )
    with open(args.out, "w") as f:
        json.dump({"summary": summary, "seeds": rows, "failures": failures}, f, indent=2)
    cams_hdr = " | ".join(f"{c} ms/frame" for c in lab.scene.cameras)
    print(f"| seed | physics steps/s | RTF physics | RTF with cameras | reset s (draws) | {cams_hdr} |")
    print("|---|---|---|---|---|" + "---|" * len(lab.scene.cameras))
    for r in rows:
        cams = " | ".join(f"{r[f'render_ms_{c}']:.1f}" for c in lab.scene.cameras)
        print(
            f"| {r['seed']} | {r['steps_per_s']:.0f} | {r['real_time_factor']:.1f} | "
            f"{r['real_time_factor_with_cameras']:.1f} | {r['reset_s']:.2f} ({r['reset_draws']:.0f}) | {cams} |"
        )
    for fail in failures:
        print(f"| {fail['seed']} | FAILED: {fail['error']} |")
    print(
        f"\nmedian: {summary.get('steps_per_s', 0):.0f} steps/s, RTF {summary.get('real_time_factor', 0):.1f}x "
        f"({summary.get('real_time_factor_with_cameras', 0):.1f}x with both cameras at {lab.camera_rate_hz:g} Hz, "
        f"{lab.intrinsics.width_px}x{lab.intrinsics.height_px}); failures {len(failures)}/{summary['n_seeds']}"
    )


if __name__ == "__main__":
    main()
