"""Fault injection: kill, hang or stall each service (and the router) while the arm moves, and check
that the system halts, stops the arm, loses nothing it committed, and runs again.

    python bench/faults.py --out out/bench_faults.json
    python bench/faults.py --services planner,skills,router --faults kill --repeats 2 --out out/f.json

The whole system runs from compose.yaml through the local launcher (TLS and access control on, its
health watch restarting what exits), with the bench as the ``operator``. For each service, fault and
repeat, one trial:
1. the lab is put back: the sim is restarted (a fresh scene; a fault can leave a vessel in the
   gripper, and a chemist would tidy the bench before the rerun);
2. ``--instruction`` is run; ``--after-s`` after its first ``execute`` phase starts (the arm moving)
   the fault is injected into the service's process group:
   ``kill``: SIGKILL;  ``stop``: SIGSTOP, held ``STOP_HOLD_S``, then SIGCONT (a hang that clears);
   ``delay``: SIGSTOP for ``DELAY_S`` (half a lease), then SIGCONT (a stall the system must ride out);
3. what is measured:
   - **halt**: the run's report says ``failed`` with an ``unavailable`` error naming the service,
     and its end (the report's ``elapsed_s`` from the run's start) comes within ``HALT_LIMIT_S`` of
     the fault. A service the run does not need (viz, heartbeat) and every ``delay`` must instead
     let the run succeed. The executive itself cannot report its own death: its fault is judged by
     the arm stopping and by the report the restarted executive gives for the run (its journal);
   - **arm**: the arm was moving at the fault and every joint is below ``STILL_RAD_S`` within
     ``HALT_LIMIT_S`` (the sim's joint stream; where the router is the fault the stream cannot
     arrive, and the sim's log line saying it stopped the arm is timed instead);
   - **committed**: the executive answers ``report`` for the run afterwards, and every progress event
     the bench received before the fault is in the recording (the recorder's own fault: its files
     still read back, up to their last complete chunk);
   - **rerun**: once every service is back (the launcher restarts what was killed), the lab is put
     back and the instruction is run again, and it must succeed within ``RUN_TIMEOUT_S``.
A trial passes when all four hold. A trial that times out counts as a failure; nothing is skipped.
Writes the JSON (every trial) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.common import write_partial, write_report  # noqa: E402
from bench.faults_observe import EventKey, Observer, recorded_progress  # noqa: E402
from schemas.executive import RunReport  # noqa: E402
from services.executive.service import REQUIRES  # noqa: E402
from services.health_watch import WatchConfig  # noqa: E402
from services.launcher import Launcher  # noqa: E402
from services.runtime.local import free_port  # noqa: E402

SERVICES = ("llm", "perception", "planner", "skills", "sim", "recorder", "executive", "viz", "heartbeat", "router")
FAULTS = ("kill", "stop", "delay")
HALT_LIMIT_S = 2.0
STOP_HOLD_S = 3.0
DELAY_S = 0.5
STILL_RAD_S = 0.01
RUN_TIMEOUT_S = 240.0
BACK_TIMEOUT_S = 90.0


@dataclass
class Trial:
    service: str
    fault: str
    repeat: int
    expect: str  # "halt" (the run must halt) or "ride" (it must succeed)
    run_id: str = ""
    status: str = ""
    error_code: str = ""
    error_service: str = ""
    halt_s: float | None = None
    arm_moving: bool | None = None
    arm_stopped_s: float | None = None
    report_kept: bool = False
    events_before: int = 0
    events_recorded: int | None = None
    back_s: float | None = None
    rerun_status: str = ""
    rerun_s: float | None = None
    failures: list[str] = field(default_factory=list)
    seen: list[EventKey] = field(default_factory=list)  # the progress events received before the fault

    @property
    def ok(self) -> bool:
        return not self.failures


def expectation(service: str, fault: str) -> str:
    return "halt" if fault != "delay" and (service in REQUIRES or service in ("executive", "router")) else "ride"


def signal_group(launcher: Launcher, name: str, sig: int) -> None:
    try:
        os.killpg(launcher.procs[name].popen.pid, sig)
    except ProcessLookupError:
        pass


def inject(launcher: Launcher, name: str, fault: str) -> None:
    """Start the fault; a stop or a stall is undone on a timer thread."""
    if fault == "kill":
        signal_group(launcher, name, signal.SIGKILL)
        return
    signal_group(launcher, name, signal.SIGSTOP)
    hold = STOP_HOLD_S if fault == "stop" else DELAY_S
    threading.Timer(hold, signal_group, args=(launcher, name, signal.SIGCONT)).start()


def reset_lab(launcher: Launcher, obs: Observer) -> None:
    """A fresh scene: restart the sim (SIGTERM; the launcher's watch starts it again) and wait for it."""
    before = launcher.procs["sim"].popen.pid
    signal_group(launcher, "sim", signal.SIGTERM)
    deadline = time.monotonic() + BACK_TIMEOUT_S
    while launcher.procs["sim"].popen.pid == before or launcher.procs["sim"].popen.poll() is not None:
        if time.monotonic() > deadline:
            raise RuntimeError("the launcher did not restart the sim")
        time.sleep(0.2)
    obs.wait_all_back(SERVICES_ON_BUS, BACK_TIMEOUT_S)
    launcher.wait_healthy("sim", BACK_TIMEOUT_S)
    launcher.wait_healthy("perception", BACK_TIMEOUT_S)


SERVICES_ON_BUS = tuple(s for s in SERVICES if s != "router")


def run_trial(launcher: Launcher, obs: Observer, t: Trial, instruction: str, after_s: float) -> None:
    reset_lab(launcher, obs)
    run = obs.start(instruction)
    t.run_id = run.run_id
    if not run.wait_phase("execute", RUN_TIMEOUT_S):
        t.failures.append(f"the run never reached execute (status {run.final.status if run.final else 'running'})")
        run.wait_final(RUN_TIMEOUT_S)
        return
    time.sleep(after_s)  # into the motion: the moment is a time after the phase began, nothing to wait on
    t.events_before = len(run.events)
    t.arm_moving = obs.arm_moving()
    t_fault = time.monotonic()
    obs.mark_fault(t_fault)
    inject(launcher, t.service, t.fault)
    # the arm
    stopped_at = obs.arm_stopped_after(t_fault, HALT_LIMIT_S + 3.0, via_log=t.service == "router")
    if t.service != "sim":  # the sim is the arm: its joint stream ends with it
        t.arm_stopped_s = None if stopped_at is None else round(stopped_at - t_fault, 3)
    # the report: the event, or (router, executive) the rpc once they are back
    final = run.wait_final(HALT_LIMIT_S + 3.0 if t.expect == "halt" else RUN_TIMEOUT_S)
    t0 = time.monotonic()
    obs.wait_all_back(SERVICES_ON_BUS, BACK_TIMEOUT_S)
    launcher.wait_all_healthy()
    t.back_s = round(time.monotonic() - t0, 2)
    if final is None or t.service == "executive":
        final = obs.report(t.run_id, RUN_TIMEOUT_S if t.expect == "ride" else 10.0)
    t.report_kept = final is not None and final.status != "running"
    judge(t, final, run.start_mono, t_fault)
    if not t.ok and t.fault == "delay" and final is not None and final.status == "running":
        run.wait_final(RUN_TIMEOUT_S)
    # the rerun
    reset_lab(launcher, obs)
    t1 = time.monotonic()
    again = obs.start(instruction).wait_final(RUN_TIMEOUT_S)
    t.rerun_s = round(time.monotonic() - t1, 2)
    t.rerun_status = again.status if again is not None else "timeout"
    if t.rerun_status != "succeeded":
        why = again.error.message if again is not None and again.error is not None else ""
        t.failures.append(f"rerun {t.rerun_status}: {why}"[:200])


def judge(t: Trial, final: RunReport | None, start_mono: float, t_fault: float) -> None:
    if final is None:
        t.failures.append("no report for the run")
        return
    t.status = final.status
    t.error_code = final.error.code if final.error is not None else ""
    t.error_service = (final.error.service or "") if final.error is not None else ""
    if t.expect == "ride":
        if final.status != "succeeded":
            t.failures.append(f"the run should have gone on; it {final.status}: "
                              f"{final.error.message if final.error else ''}"[:200])
    else:
        if final.status != "failed" or t.error_code != "unavailable":
            t.failures.append(f"the run should have halted on unavailable; it {final.status} ({t.error_code})")
        # a hung executive that resumes finds itself cut off from the bus, and says so (router)
        named = {"executive": ("executive", "router")}.get(t.service, (t.service,))
        if t.error_service not in named:
            t.failures.append(f"the report names {t.error_service!r}, not {' or '.join(named)!r}")
        if t.service != "executive":
            t.halt_s = round(start_mono + final.elapsed_s - t_fault, 3)
            if t.halt_s > HALT_LIMIT_S:
                t.failures.append(f"halted {t.halt_s:.2f} s after the fault (limit {HALT_LIMIT_S:g} s)")
        if t.service != "sim":
            if not t.arm_moving:
                t.failures.append("the arm was not moving at the fault (the trial did not test a stop)")
            if t.arm_stopped_s is None or t.arm_stopped_s > HALT_LIMIT_S:
                t.failures.append(f"the arm was not still within {HALT_LIMIT_S:g} s (stopped: {t.arm_stopped_s})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--services", default=",".join(SERVICES), help=f"comma-separated subset of {','.join(SERVICES)}")
    ap.add_argument("--faults", default=",".join(FAULTS), help="comma-separated subset of kill,stop,delay")
    ap.add_argument("--repeats", type=int, default=1, help="trials per service and fault")
    ap.add_argument("--instruction", default="move bottle_A to G4", help="what each trial runs")
    ap.add_argument("--after-s", type=float, default=0.5, help="the fault comes this long into the first execute")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/bench_faults.json"))
    a = ap.parse_args()
    services = [s for s in a.services.split(",") if s]
    faults = [f for f in a.faults.split(",") if f]
    if bad := [s for s in services if s not in SERVICES] + [f for f in faults if f not in FAULTS]:
        ap.error(f"unknown {bad}; services: {', '.join(SERVICES)}; faults: {', '.join(FAULTS)}")
    trials = [Trial(s, f, k, expectation(s, f)) for s in services for f in faults for k in range(a.repeats)]
    config: dict[str, Any] = {"instruction": a.instruction, "after_s": a.after_s, "halt_limit_s": HALT_LIMIT_S,
                              "stop_hold_s": STOP_HOLD_S, "delay_s": DELAY_S}
    with tempfile.TemporaryDirectory(prefix="autochem-faults-") as tmp:
        data = pathlib.Path(tmp)
        obs_out = Observer.log_sink()
        watch = WatchConfig(budget=10_000, backoff_max_s=1.0)
        launcher = Launcher(port=free_port(), data_dir=data, out=obs_out, watch=watch)
        stop_watch = threading.Event()
        try:
            launcher.start()
            launcher.wait_all_healthy()
            threading.Thread(target=launcher.watch, args=(stop_watch,), daemon=True).start()
            with Observer(launcher.bus_config("operator"), obs_out) as obs:
                for k, t in enumerate(trials, start=1):
                    print(f"[{k}/{len(trials)}] {t.service} {t.fault} (expect {t.expect}) ...", file=sys.stderr, flush=True)
                    try:
                        run_trial(launcher, obs, t, a.instruction, a.after_s)
                    except Exception as exc:  # a trial that breaks the bench is a failed trial, not a skip
                        t.failures.append(f"{type(exc).__name__}: {exc}"[:200])
                    print(f"    {'ok' if t.ok else 'FAIL: ' + '; '.join(t.failures)}", file=sys.stderr, flush=True)
                    t.seen = obs.events_before_fault(t.run_id) if t.run_id else []
                    write_partial(a.out, summarise(trials[:k]), config, trials[:k])
        finally:
            stop_watch.set()
            launcher.stop()
        recorded = recorded_progress(data / "recordings")
        for t in trials:
            t.events_recorded = sum(1 for e in t.seen if e in recorded)
            if t.service != "recorder" and t.events_recorded < len(t.seen):
                t.failures.append(f"{len(t.seen) - t.events_recorded} of {len(t.seen)} progress events before "
                                  "the fault are not in the recording")
    rows = [[t.service, t.fault, t.expect, t.status or "-", t.error_service or "-",
             "-" if t.halt_s is None else f"{t.halt_s:.2f}", "-" if t.arm_stopped_s is None else f"{t.arm_stopped_s:.2f}",
             "yes" if t.report_kept else "no", f"{t.events_recorded}/{t.events_before}", t.rerun_status or "-",
             "ok" if t.ok else "FAIL"] for t in trials]
    write_report(a.out, summary=summarise(trials), config=config, trials=[trial_doc(t) for t in trials],
                 header=["service", "fault", "expect", "run", "names", "halt s", "arm still s", "report kept",
                         "events recorded", "rerun", "result"], rows=rows,
                 title=f"Fault injection: {sum(t.ok for t in trials)}/{len(trials)} trials pass")
    return 0 if all(t.ok for t in trials) else 1


def trial_doc(t: Trial) -> dict[str, Any]:
    return {k: v for k, v in t.__dict__.items() if k != "seen"} | {"ok": t.ok}


def summarise(trials: list[Trial]) -> dict[str, Any]:
    halts = [t.halt_s for t in trials if t.halt_s is not None]
    stops = [t.arm_stopped_s for t in trials if t.arm_stopped_s is not None and t.expect == "halt"]
    return {"trials": len(trials), "passed": sum(t.ok for t in trials),
            "failed": [f"{t.service}/{t.fault}/{t.repeat}" for t in trials if not t.ok],
            "worst_halt_s": max(halts, default=None), "worst_arm_still_s": max(stops, default=None)}


if __name__ == "__main__":
    sys.exit(main())
