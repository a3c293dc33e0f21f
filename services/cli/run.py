"""``autochem run "sentence"``: one instruction through the executive, its progress, its report.

The command subscribes to the executive's events (``lab/executive/event/**``) before it sends the
sentence (``executive/rpc/run``), shows each phase of each step as it starts (``progress``), and
prints the final report. It also asks ``executive/rpc/report`` every ``POLL_S``, so that a final
event it missed (a subscription that came up late, a router that dropped it) cannot leave it
waiting. Ctrl-C, or ``--timeout``, cancels the run (``executive/rpc/cancel``: the arm stops) and
waits for the report of the cancelled run; a second Ctrl-C leaves at once.
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

import msgspec

from schemas import executive as ex
from schemas.base import Error
from services.cli import EXIT_FAILED, EXIT_NO_ROUTER, EXIT_OK, EXIT_USAGE, bus_config
from services.cli.progress import Display, display_for
from services.runtime.bus import Bus, BusUnavailable, RpcError
from services.runtime.config import ConfigError

DESCRIPTION = "Send one instruction to the executive, show its progress (a bar per step on a terminal, a line per " \
    "phase otherwise, on stderr) and print its final report (stdout). Ctrl-C cancels the run: the arm stops."
EXIT_CODES = ((EXIT_OK, "the run succeeded"),
              (EXIT_FAILED, "the run failed, was refused (before anything moved, or by the executive) or was "
                            "cancelled, or no executive answered"),
              (EXIT_USAGE, "bad usage or bad configuration"),
              (EXIT_NO_ROUTER, "no router answered"))

POLL_S = 2.0  # how often the report is asked for while the run goes on
CALL_TIMEOUT_S = 10.0
LOST_AFTER = 3  # report requests in a row that get no answer: the executive is gone
CANCEL_WAIT_S = 60.0  # how long the report of a cancelled run may take
# Progress and report arrive on two subscriptions, each on its own worker thread, so the report can
# overtake the last progress events; the executive publishes a run's "finish" event before its
# report, so once the report is in, the events up to "finish" are awaited this long at most.
FINISH_WAIT_S = 1.0


def _seconds(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("sentence", help='the instruction, quoted: "stir flask_B for 10 s"')
    ap.add_argument("--json", action="store_true", help="print the final report as JSON (a RunReport) instead of text")
    ap.add_argument("--progress", choices=("auto", "bars", "lines", "off"), default="auto",
                    help="how progress is shown on stderr (default auto: bars on a terminal, lines otherwise)")
    ap.add_argument("--timeout", type=_seconds, metavar="S", help="cancel the run after S seconds (default: never)")


@dataclass(frozen=True)
class Outcome:
    """How a run ended: its final report, or the error that kept it from having one."""

    report: ex.RunReport | None = None
    error: Error | None = None

    @property
    def exit_code(self) -> int:
        return EXIT_OK if self.report is not None and self.report.status == "succeeded" else EXIT_FAILED

    def summary(self) -> str:
        """The one line that says why the run did not succeed ("" when it did)."""
        if self.report is None:
            assert self.error is not None
            return self.error.message
        rep = self.report
        if rep.status == "succeeded":
            return ""
        why = rep.error.message if rep.error is not None else rep.status
        if rep.status == "cancelled":
            return f"cancelled: {why}" if rep.error is not None else "cancelled"
        step = next((s for s in rep.steps if s.index == rep.failed_step), None)
        where = f" at step {step.index} ({step.operator})" if step is not None else ""
        return f"{'failed' if rep.moved else 'refused before anything moved'}{where}: {why}"


Event = tuple[str, Any]  # ("progress", RunProgress) | ("report", RunReport) | ("interrupt", None)


class Follower:
    """Follows one run over ``bus`` to its end. ``events`` is fed by the subscriptions and by the
    SIGINT handler (``interrupt``); the rest is plain polling with a deadline."""

    def __init__(self, bus: Bus, display: Display, *, timeout_s: float | None = None, poll_s: float = POLL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.bus, self.display, self.timeout_s, self.poll_s, self.clock = bus, display, timeout_s, poll_s, clock
        self.events: queue.SimpleQueue[Event] = queue.SimpleQueue()  # put() is safe in a signal handler
        bus.subscribe(ex.PROGRESS, lambda p: self.events.put(("progress", p)))
        bus.subscribe(ex.FINAL, lambda r: self.events.put(("report", r)))

    def interrupt(self) -> None:
        self.events.put(("interrupt", None))

    def run(self, text: str) -> Outcome:
        try:
            acc = self.bus.call(ex.RUN, ex.RunRequest(text=text), timeout_s=CALL_TIMEOUT_S)
        except RpcError as exc:
            what = "no executive answered (is it running?)" if exc.error.code == "unavailable" else \
                "the executive refused the run"
            return Outcome(error=Error(code=exc.error.code, message=f"{what}: {exc.error.message}",
                                       field=exc.error.field))
        self.display.note(f"run {acc.run_id}: {text}")
        return self._follow(acc.run_id)

    def _follow(self, run_id: str) -> Outcome:
        t0 = self.clock()
        cancel_at = t0 + self.timeout_s if self.timeout_s is not None else None
        give_up_at: float | None = None  # set once a cancel is sent
        next_poll, lost = t0 + self.poll_s, 0
        finished = False  # the run's "finish" event has been shown
        while True:
            now = self.clock()
            try:
                kind, msg = self.events.get(timeout=max(next_poll - now, 0.0))
            except queue.Empty:
                kind, msg = "", None
            if kind == "progress" and msg.run_id == run_id:
                self.display.phase(msg)
                finished = finished or msg.phase == "finish"
            elif kind == "report" and msg.run_id == run_id:
                return self._ended(run_id, msg, finished)
            elif kind == "interrupt":
                if give_up_at is not None:
                    return Outcome(error=Error(code="cancelled", message=f"interrupted; run {run_id} was told to "
                                               "cancel, its report has not come"))
                give_up_at = self._cancel(run_id, "interrupted")
            now = self.clock()
            if cancel_at is not None and now >= cancel_at and give_up_at is None:
                give_up_at = self._cancel(run_id, f"no report after {self.timeout_s:g} s")
            if give_up_at is not None and now >= give_up_at:
                return Outcome(error=Error(code="timeout", message=f"run {run_id} was told to cancel and sent no "
                                           f"report within {CANCEL_WAIT_S:g} s"))
            if now >= next_poll:
                next_poll = now + self.poll_s
                try:
                    rep = self.bus.call(ex.REPORT, ex.RunRef(run_id=run_id), timeout_s=CALL_TIMEOUT_S)
                except RpcError as exc:
                    lost += 1
                    if lost >= LOST_AFTER:
                        return Outcome(error=Error(code="unavailable", message=f"the executive stopped answering "
                                                   f"during run {run_id}: {exc.error.message}"))
                    continue
                lost = 0
                if rep.status != "running":
                    return self._ended(run_id, rep, finished)

    def _ended(self, run_id: str, report: ex.RunReport, finished: bool) -> Outcome:
        """The run is over: show the progress events still on their way (see FINISH_WAIT_S)."""
        deadline = self.clock() + FINISH_WAIT_S
        while not finished and (left := deadline - self.clock()) > 0:
            try:
                kind, msg = self.events.get(timeout=left)
            except queue.Empty:
                break
            if kind == "progress" and msg.run_id == run_id:
                self.display.phase(msg)
                finished = msg.phase == "finish"
        return Outcome(report=report)

    def _cancel(self, run_id: str, why: str) -> float:
        """Ask the executive to cancel; returns the time after which its report is no longer awaited."""
        try:
            reply = self.bus.call(ex.CANCEL, ex.RunRef(run_id=run_id), timeout_s=CALL_TIMEOUT_S)
            self.display.note(f"{why}: cancelling run {run_id}: {reply.detail}")
        except RpcError as exc:
            self.display.note(f"{why}: the cancel of run {run_id} got no answer: {exc.error.message}")
        return self.clock() + CANCEL_WAIT_S


def report_lines(rep: ex.RunReport) -> list[str]:
    """The report as text: the run's status, then one line per step."""
    lines = [f"{rep.status} in {rep.elapsed_s:.1f} s: {rep.text}"]
    for st in rep.steps:
        parts: list[str] = [st.status]
        if st.decision is not None and st.decision.main_tool is not None:
            parts.append(f"tool {st.decision.main_tool}")
        if st.tool_changes:
            parts.append(f"tool changes {', '.join(st.tool_changes)}")
        if st.rearrangements:
            parts.append("moved " + ", ".join(f"{r.object_id} -> {r.target_cell}" for r in st.rearrangements))
        if st.plan_attempts:
            parts.append(f"planning {st.planning_time_s:.1f} s ({st.plan_attempts} plan(s))")
        if st.pour is not None:
            parts.append(f"poured {st.pour.poured_g:.3f} g of {st.pour.target_g:.3f} g")
        if st.error is not None:
            parts.append(st.error.message)
        lines.append(f"  {st.index}. {st.operator}: " + "; ".join(parts))
    return lines


def print_outcome(out: Outcome, as_json: bool, stdout: IO[str], stderr: IO[str]) -> None:
    if out.report is not None:
        if as_json:
            stdout.write(json.dumps(msgspec.to_builtins(out.report)) + "\n")
        else:
            stdout.write("\n".join(report_lines(out.report)) + "\n")
        stdout.flush()
    if out.exit_code != EXIT_OK:
        stderr.write(f"autochem run: {out.summary()}\n")


def run(args: argparse.Namespace) -> int:
    try:
        cfg = bus_config(args, "cli")
    except ConfigError as exc:
        print(f"autochem run: bad configuration: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if not args.sentence.strip():
        print("autochem run: the sentence is empty", file=sys.stderr)
        return EXIT_USAGE
    try:
        bus = Bus.open(cfg)
    except BusUnavailable as exc:
        print(f"autochem run: {exc}", file=sys.stderr)
        return EXIT_NO_ROUTER
    mode = args.progress
    display = display_for(sys.stderr, None if mode == "auto" else mode == "bars") if mode != "off" else _Quiet()
    with bus:
        follower = Follower(bus, display, timeout_s=args.timeout)
        previous = signal.signal(signal.SIGINT, lambda *_: follower.interrupt())
        try:
            outcome = follower.run(args.sentence)
        finally:
            signal.signal(signal.SIGINT, previous)
            display.close()
    print_outcome(outcome, args.json, sys.stdout, sys.stderr)
    return outcome.exit_code


class _Quiet:
    """``--progress off``: nothing on stderr but the final error."""

    def phase(self, p: ex.RunProgress) -> None:
        pass

    def note(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass
