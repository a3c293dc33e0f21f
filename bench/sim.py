"""Sim benchmark: physics steps per second, render time per frame per camera, real-time factor of
the core, and the real-time factor the bus service reaches with its cameras off and on.

    python bench/sim.py --seeds 0-4 --out /tmp/sim_bench.json

Each seed: reset (random scene, redrawn until every tag is visible), 2 s of sim time with the
arm tracking a joint trajectory (physics and devices), the same again while rendering both
cameras at their rate, then 5 timed renders per camera. A seed that raises counts as a failure.

Service (``--service-s`` wall seconds per run, 0 to skip): a loopback router and
``python -m services.sim`` with ``AUTOCHEM_SIM_RTF=max`` on the first seed's scene, once with
``AUTOCHEM_SIM_CAMERA_HZ=0`` and once at the layout's 5 Hz; a client subscribed to the clock and
to both cameras (as perception would be) measures sim seconds per wall second from the clock
messages and counts the frames stamped inside that window that reach it (against two per 1/5 s
of sim time: camera frames are lossy, so a slow subscriber may miss some). A run that does not come up or publishes no clock
counts as a failure, and so does one that does not exit cleanly (code 0) on SIGTERM.

Pacing (``--pace-s`` wall seconds, 0 to skip): the sim thread (``SimLoop``, no bus, cameras off) at
``--pace-rtf`` (2 by default) on the first seed's scene; reported are the sim seconds per wall second
it achieved over that span (``paced_rtf``), its error against the target, and the factor the loop
itself reports (``paced_rtf_reported``). A run that raises counts as a failure.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import tempfile
import threading
import time
from typing import Any

import numpy as np

from schemas.base import Error, Message
from schemas.keys import Route
from schemas.sim import CAM1, CAM2, CLOCK, FrameHeader, JointTrajectory
from services.runtime.bus import Bus
from services.runtime.config import BusConfig
from services.runtime.local import spawn_service, start_router, stop_process, wait_alive
from services.sim.config import SimConfig
from services.sim.lab import TIMESTEP_S, Lab
from services.sim.loop import SimLoop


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


def run_service(seed: int, camera_hz: float, wall_s: float) -> dict[str, float]:
    """The service's achieved real-time factor at RTF=max over ``wall_s`` (see the module docstring)."""
    router = start_router()
    svc = spawn_service("services.sim", router, env={"AUTOCHEM_SIM_RTF": "max", "AUTOCHEM_SIM_SEED": str(seed),
                                                    "AUTOCHEM_SIM_CAMERA_HZ": f"{camera_hz:g}"})
    clocks: list[tuple[float, int]] = []
    frame_stamps: list[int] = []
    lock = threading.Lock()

    def on_clock(m: Any) -> None:
        with lock:
            clocks.append((time.monotonic(), m.sim_time_ns))

    def on_frame(item: Any) -> None:
        with lock:
            frame_stamps.append(item[0].header.stamp_ns)

    try:
        with Bus.open(BusConfig(service="perception", endpoint=router.endpoint)) as bus:
            bus.subscribe(CLOCK, on_clock)
            bus.subscribe(CAM1, on_frame)
            bus.subscribe(CAM2, on_frame)
            wait_alive(bus, "sim", svc, timeout_s=120)
            time.sleep(1.0)  # past the start-up transient
            with lock:
                start = len(clocks)
            time.sleep(wall_s)
            with lock:
                window = clocks[start:]
            time.sleep(1.0)  # frames stamped inside the window may still be on their way
            with lock:
                stamps = list(frame_stamps)
    finally:
        rc = stop_process(svc)
        stop_process(router.proc)
    if len(window) < 2:
        raise RuntimeError("no clock messages in the measuring window")
    if rc != 0:
        raise RuntimeError(f"the sim service exited with code {rc} on SIGTERM")
    (w0, s0), (w1, s1) = window[0], window[-1]
    sim_s = (s1 - s0) * 1e-9
    # Frames go out at the multiples of 1/camera_hz of sim time, both cameras each time.
    expected = 0
    if camera_hz > 0:
        period_ns = round(1e9 / camera_hz)
        expected = 2 * (s1 // period_ns - s0 // period_ns)
    received = sum(1 for st in stamps if s0 < st <= s1)
    return {"real_time_factor": sim_s / (w1 - w0), "sim_s": sim_s, "frames_received": float(received),
            "frames_expected": float(expected), "exit_code": float(rc)}


class _Discard:
    """A sink for the sim loop's messages that keeps none (the pacing run measures only time)."""

    def put(self, route: Route, msg: Message, request_id: str = "") -> None:
        pass

    def put_frame(self, route: Route, header: FrameHeader, data: bytes) -> None:
        pass

    def report(self, error: Error) -> None:
        raise RuntimeError(f"the sim loop reported: {error.message}")


def run_pacing(seed: int, rtf: float, wall_s: float) -> dict[str, float]:
    """The sim thread paced to ``rtf``: achieved sim s per wall s over ``wall_s`` (module docstring)."""
    with tempfile.TemporaryDirectory(prefix="bench_sim_pace_") as tmp:
        loop = SimLoop(Lab, _Discard(), SimConfig(rtf=rtf, seed=seed, camera_hz=0.0,
                                                  calibration=pathlib.Path(tmp) / "calib.json"))
        loop.start()
        try:
            time.sleep(0.5)  # past the start-up transient
            s0, w0 = loop.call(lambda lab: lab.d.time), time.monotonic()
            time.sleep(wall_s)  # the span measured
            s1, w1 = loop.call(lambda lab: lab.d.time), time.monotonic()
            reported = loop.call(lambda lab: loop.real_time_factor())
        finally:
            loop.join()
    achieved = (s1 - s0) / (w1 - w0)
    return {"target_rtf": rtf, "paced_rtf": achieved, "paced_rtf_error": achieved / rtf - 1.0,
            "paced_rtf_reported": reported, "wall_s": w1 - w0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--out", default="sim_bench.json")
    ap.add_argument("--sim-s", type=float, default=2.0)
    ap.add_argument("--renders", type=int, default=5)
    ap.add_argument("--service-s", type=float, default=5.0, help="wall seconds per service run (0: skip)")
    ap.add_argument("--pace-s", type=float, default=3.0, help="wall seconds of the paced sim thread (0: skip)")
    ap.add_argument("--pace-rtf", type=float, default=2.0, help="the real-time factor it is paced to")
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
    lab.close()
    service: dict[str, dict[str, float]] = {}
    service_failures: list[dict[str, object]] = []
    if args.service_s > 0:
        seed0 = parse_seeds(args.seeds)[0]
        for label, hz in (("cameras_off", 0.0), ("cameras_on", lab.camera_rate_hz)):
            try:
                service[label] = run_service(seed0, hz, args.service_s)
            except Exception as e:  # counted, never skipped
                service_failures.append({"run": label, "error": f"{type(e).__name__}: {e}"})
    pacing: dict[str, float] = {}
    pace_failures: list[dict[str, object]] = []
    if args.pace_s > 0:
        try:
            pacing = run_pacing(parse_seeds(args.seeds)[0], args.pace_rtf, args.pace_s)
        except Exception as e:  # counted, never skipped
            pace_failures.append({"run": "pacing", "error": f"{type(e).__name__}: {e}"})
    keys = [k for k in rows[0] if k != "seed"] if rows else []
    summary: dict[str, float | int] = {k: statistics.median(r[k] for r in rows) for k in keys}
    for label, res in service.items():
        summary[f"service_rtf_{label}"] = res["real_time_factor"]
    summary.update(
        n_seeds=len(rows) + len(failures),
        failures=len(failures),
        service_runs=len(service) + len(service_failures),
        service_failures=len(service_failures),
        pace_runs=len(pace_failures) + (1 if pacing else 0),
        pace_failures=len(pace_failures),
        **{k: v for k, v in pacing.items() if k.startswith(("paced_", "target_"))},
        width_px=lab.intrinsics.width_px,
        camera_rate_hz=lab.camera_rate_hz,
        height_px=lab.intrinsics.height_px,
        timestep_s=TIMESTEP_S,
        cpu_count=os.cpu_count() or 0,
    )
    with open(args.out, "w") as f:
        json.dump({"summary": summary, "seeds": rows, "failures": failures, "service": service,
                   "service_failures": service_failures, "pacing": pacing, "pace_failures": pace_failures},
                  f, indent=2)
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
    if args.service_s > 0:
        print("\n| service (RTF=max, client on clock + both cameras) | achieved RTF | sim s | frames received / expected |")
        print("|---|---|---|---|")
        for label, res in service.items():
            print(f"| {label.replace('_', ' ')} | {res['real_time_factor']:.2f} | {res['sim_s']:.1f} | "
                  f"{res['frames_received']:.0f} / {res['frames_expected']:.0f} |")
        for fail in service_failures:
            print(f"| {fail['run']} | FAILED: {fail['error']} | | |")
    if args.pace_s > 0:
        print("\n| sim thread (no bus, cameras off) | target RTF | achieved RTF | error | reported RTF |")
        print("|---|---|---|---|---|")
        if pacing:
            print(f"| paced over {pacing['wall_s']:.1f} s | {pacing['target_rtf']:g} | {pacing['paced_rtf']:.3f} | "
                  f"{100 * pacing['paced_rtf_error']:+.1f} % | {pacing['paced_rtf_reported']:.3f} |")
        for fail in pace_failures:
            print(f"| pacing | FAILED: {fail['error']} | | | |")


if __name__ == "__main__":
    main()
