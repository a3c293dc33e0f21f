"""Fuzz every rpc and command route from its JSON Schema, against the real services on a loopback bus.

    python bench/fuzz.py --examples 20 --seconds 30 --out out/bench_fuzz.json
    python bench/fuzz.py --examples 200 --seconds 120 --routes 'sim/*' --out out/bench_fuzz_sim.json

A router (open: the access control has its own tests) and the services that own the chosen routes
run as processes (``sim`` too under ``skills``, ``perception`` and ``executive``, which call it),
with rate limits off so that every payload reaches the decoder and the handler. For each route,
Hypothesis draws up to ``--examples`` payloads (``bench/fuzz_payloads.py``: valid ones from the
route's JSON Schema, and malformed ones), for at most ``--seconds`` each, from a fixed seed:
- an rpc request must get, within the per-call time-out, the route's reply type or a typed
  ``Error``; a payload the schema refuses must get ``decode`` or ``validation``, and one it takes
  must not;
- a command is put, and the service must still answer ``ping``; a payload the schema refuses must
  be reported on the service's ``event/error``.
After each route the service's process must still run, and at the end its log must hold no
traceback. The planner's valid requests ask for a small budget (``cap_planner``), so that none
plans for the full 60 s. Time-outs, untyped replies, missing replies, crashes and the decoder
disagreeing with the schema are failures; they are counted, never skipped. Writes JSON with a
top-level ``summary`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import fnmatch
import pathlib
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any, TextIO

import msgspec
from hypothesis import HealthCheck, Phase, given, seed, settings

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.common import write_report  # noqa: E402
from bench.fuzz_payloads import Payload, RouteSchema  # noqa: E402
from schemas.base import Error, Ping  # noqa: E402
from schemas.keys import Route, error_route, health_route, ping_route  # noqa: E402
from schemas.table import ROUTES  # noqa: E402
from services.runtime.bus import Bus, RpcError  # noqa: E402
from services.runtime.config import BusConfig  # noqa: E402
from services.runtime.local import Router, start_router, stop_process, wait_alive  # noqa: E402

SEED = 20261218
REFUSALS = ("decode", "validation")
# what each service needs to start quickly and alone; rate limits off for all (module docstring)
SERVICE_ENV: dict[str, dict[str, str]] = {
    "heartbeat": {},
    "sim": {"AUTOCHEM_SIM_RTF": "max", "AUTOCHEM_SIM_SEED": "3", "AUTOCHEM_SIM_CAMERA_HZ": "0", "MUJOCO_GL": "egl"},
    "perception": {},
    "planner": {"AUTOCHEM_PLANNER_PARTICLES": "64", "AUTOCHEM_PLANNER_MAX_STEPS": "60"},
    "llm": {"AUTOCHEM_LLM_BACKEND": "parser", "AUTOCHEM_LLM_ALLOWED_BACKENDS": "parser"},
    "skills": {},
    "executive": {},
}
NEEDS: dict[str, tuple[str, ...]] = {"skills": ("sim",), "perception": ("sim",), "executive": ("sim",)}
FUZZED_SERVICES = tuple(SERVICE_ENV)
"""The services this fuzz starts; the others' routes (the launcher's status, the recorder's,
viz's and the viewer's ping) are listed in the report as not fuzzed."""


def cap_planner(doc: dict[str, Any]) -> dict[str, Any]:
    """A valid plan request with a budget of a few seconds at most: few particles and steps."""
    return {**doc, "particles": 1 + abs(int(doc.get("particles", 0))) % 8,
            "max_steps": 1 + abs(int(doc.get("max_steps", 0))) % 10,
            "time_budget_s": min(abs(float(doc.get("time_budget_s", 1.0))), 2.0)}


CAPS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "planner/rpc/plan": cap_planner, "planner/rpc/feasibility": cap_planner}
CALL_TIMEOUT_S: dict[str, float] = {"planner": 40.0}
DEFAULT_CALL_TIMEOUT_S = 15.0


def fuzzable_routes(pattern: str = "*") -> list[Route]:
    """The rpc and cmd routes of the table that ``pattern`` (an fnmatch glob on ``svc/kind/name``) names."""
    return [r for r in ROUTES if r.kind in ("rpc", "cmd") and fnmatch.fnmatchcase(r.rel, pattern)]


@dataclass
class Tally:
    """What one route's fuzz sent and got back."""

    route: str
    sent: int = 0
    valid: int = 0
    replies: int = 0
    errors: dict[str, int] = field(default_factory=dict)
    kinds: dict[str, int] = field(default_factory=dict)
    timeouts: int = 0
    untyped: int = 0
    crashes: int = 0
    failures: list[str] = field(default_factory=list)
    seconds: float = 0.0
    skipped: str = ""

    def fail(self, what: str, p: Payload | None = None) -> None:
        self.failures.append(what + (f" [{p.kind}, {p.encoding}] {p.preview()}" if p else ""))


class Lab:
    """A router and the fuzzed services, each logging to a file of ``logdir``."""

    def __init__(self, services: tuple[str, ...], logdir: pathlib.Path) -> None:
        self.logdir = logdir
        self.router: Router = start_router()
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, TextIO] = {}
        self._codes: dict[str, int] | None = None
        self.bus = Bus.open(BusConfig(service="executive", endpoint=self.router.endpoint))
        try:
            for name in services:
                self._start(name)
            for name in services:
                wait_alive(self.bus, name, self.procs[name], timeout_s=180)
        except BaseException:
            self.close()
            raise

    def _start(self, name: str) -> None:
        log = self._logs[name] = open(self.logdir / f"{name}.log", "w")  # noqa: SIM115  (closed in close())
        env = self.router.env(AUTOCHEM_RATE_LIMITS="off", OMP_NUM_THREADS="1", **SERVICE_ENV[name])
        self.procs[name] = subprocess.Popen([sys.executable, "-m", f"services.{name}"], env=env, stdout=log,
                                            stderr=subprocess.STDOUT, cwd=REPO)

    def log(self, name: str) -> str:
        return (self.logdir / f"{name}.log").read_text(errors="replace")

    def tracebacks(self, name: str) -> list[str]:
        """The lines that start a traceback in ``name``'s log, each with the log line before it."""
        lines = self.log(name).splitlines()
        return [f"{lines[i - 1] if i else ''} | {line}" for i, line in enumerate(lines)
                if line.startswith("Traceback")]

    def close(self) -> dict[str, int]:
        """Stop every service (SIGTERM) and the router; returns each service's exit code (the first
        call's, on a later call)."""
        if self._codes is not None:
            return self._codes
        codes = self._codes = {name: stop_process(p) for name, p in self.procs.items()}
        self.bus.close()
        stop_process(self.router.proc)
        for f in self._logs.values():
            f.close()
        return codes


def services_for(routes: list[Route]) -> tuple[str, ...]:
    owners = {r.service for r in routes if r.service in FUZZED_SERVICES}
    needed = owners | {n for o in owners for n in NEEDS.get(o, ())}
    return tuple(s for s in FUZZED_SERVICES if s in needed)


class Fuzzer:
    """Sends payloads to one lab and checks what comes back (module docstring)."""

    def __init__(self, lab: Lab) -> None:
        self.lab = lab
        self.bus = lab.bus
        self._lock = threading.Lock()
        self._errors: list[Error] = []
        self._watched: set[str] = set()

    def _on_error(self, e: Error) -> None:
        with self._lock:
            self._errors.append(e)

    def _watch_errors(self, service: str) -> None:
        """Subscribe to ``service``'s error events and wait until it knows the subscription: a
        health message reaching a subscription declared after it (tests/waits.py, wait_heard)."""
        if service in self._watched:
            return
        self.bus.subscribe(error_route(service), self._on_error)
        heard = threading.Event()
        sub = self.bus.session.declare_subscriber(self.bus.key(health_route(service)), lambda _s: heard.set())
        try:
            if not heard.wait(15):
                raise RuntimeError(f"no health message from {service} within 15 s")
        finally:
            sub.undeclare()
        self._watched.add(service)

    def refusals_on(self, key: str) -> int:
        with self._lock:
            return sum(1 for e in self._errors if e.code in REFUSALS and e.message.startswith(key + ":"))

    def errors_on(self, key: str) -> list[Error]:
        with self._lock:
            return [e for e in self._errors if e.message.startswith(key + ":")]

    def run(self, route: Route, examples: int, seconds: float) -> Tally:
        tally = Tally(route=route.rel)
        proc = self.lab.procs.get(route.service)
        if proc is None:
            tally.skipped = f"{route.service} is not started by the fuzz"
            return tally
        rs = RouteSchema(route)
        timeout_s = CALL_TIMEOUT_S.get(route.service, DEFAULT_CALL_TIMEOUT_S)
        send = self._rpc if route.kind == "rpc" else self._cmd
        key = self.bus.key(route)
        pub: Any = None
        if route.kind == "cmd":
            self._watch_errors(route.service)
            pub = self.bus.session.declare_publisher(key)
            wait = time.monotonic() + 15
            while not pub.matching_status.matching:
                if time.monotonic() > wait:
                    tally.fail(f"{route.service} never subscribed to {key}")
                    return tally
                time.sleep(0.005)
        t0 = time.monotonic()

        @seed(SEED)
        @settings(max_examples=examples, deadline=None, database=None, phases=(Phase.explicit, Phase.generate),
                  suppress_health_check=list(HealthCheck), derandomize=False)
        @given(rs.payloads(CAPS.get(route.rel)))
        def one(p: Payload) -> None:
            if time.monotonic() - t0 > seconds or proc.poll() is not None:
                return
            tally.sent += 1
            tally.valid += p.valid
            tally.kinds[p.kind] = tally.kinds.get(p.kind, 0) + 1
            send(route, rs, p, tally, timeout_s, pub)

        try:
            one()
        finally:
            if pub is not None:
                pub.undeclare()
        tally.seconds = round(time.monotonic() - t0, 2)
        if proc.poll() is not None:
            tally.crashes += 1
            tally.fail(f"{route.service} exited with code {proc.returncode}")
        if route.kind == "cmd":
            for e in self.errors_on(key):
                tally.errors[e.code] = tally.errors.get(e.code, 0) + 1
        return tally

    def _rpc(self, route: Route, rs: RouteSchema, p: Payload, tally: Tally, timeout_s: float, _pub: Any) -> None:
        key = self.bus.key(route)
        kw: dict[str, Any] = {"encoding": p.encoding} if p.encoding is not None else {}
        replies = list(self.bus.session.get(key, payload=p.data, timeout=timeout_s, **kw))
        if not replies:
            tally.fail("no reply at all", p)
            return
        r = replies[0]
        if r.ok is not None:
            try:
                msgspec.json.decode(r.ok.payload.to_bytes(), type=route.reply)
            except msgspec.DecodeError as exc:
                tally.untyped += 1
                tally.fail(f"a reply that is not {route.reply.__name__ if route.reply else '?'}: {exc}", p)
                return
            tally.replies += 1
            if not p.valid:
                tally.fail("the schema refuses this payload, the service took it", p)
            return
        data = r.err.payload.to_bytes() if r.err is not None else b""
        try:
            err = msgspec.json.decode(data, type=Error)
        except msgspec.DecodeError:
            if data.strip().lower() == b"timeout":
                tally.timeouts += 1
                tally.fail(f"no answer within {timeout_s:g} s", p)
            else:
                tally.untyped += 1
                tally.fail(f"an error reply that is not an Error: {data[:200]!r}", p)
            return
        tally.errors[err.code] = tally.errors.get(err.code, 0) + 1
        if err.code == "internal":
            tally.fail(f"internal error: {err.message[:300]}", p)
        elif p.valid and err.code in REFUSALS:
            tally.fail(f"the schema takes this payload, the decoder refused it: {err.message[:300]}", p)
        elif not p.valid and err.code not in REFUSALS:
            tally.fail(f"the schema refuses this payload, the service answered {err.code}: {err.message[:200]}", p)

    def _cmd(self, route: Route, rs: RouteSchema, p: Payload, tally: Tally, timeout_s: float, pub: Any) -> None:
        key = self.bus.key(route)
        before = self.refusals_on(key)
        kw: dict[str, Any] = {"encoding": p.encoding} if p.encoding is not None else {}
        pub.put(p.data, **kw)
        if not p.valid:
            deadline = time.monotonic() + timeout_s
            while self.refusals_on(key) <= before:
                if time.monotonic() > deadline:
                    tally.timeouts += 1
                    tally.fail(f"no decode/validation error on {route.service}/event/error within {timeout_s:g} s", p)
                    break
                time.sleep(0.002)
        try:
            self.bus.call(ping_route(route.service), Ping(payload="fuzz"), timeout_s=timeout_s)
            tally.replies += 1
        except RpcError as exc:
            tally.fail(f"ping after the command: {exc}", p)


@contextmanager
def fuzz_lab(routes: list[Route], logdir: pathlib.Path | None = None) -> Iterator[Fuzzer]:
    """A lab for ``routes`` and its fuzzer; on exit, every service stopped (exit codes checked by the caller
    through ``Fuzzer.lab``)."""
    with tempfile.TemporaryDirectory(prefix="autochem-fuzz-") as tmp:
        lab = Lab(services_for(routes), logdir or pathlib.Path(tmp))
        try:
            yield Fuzzer(lab)
        finally:
            lab.close()


def run(routes: list[Route], examples: int, seconds: float, logdir: pathlib.Path | None = None
        ) -> tuple[list[Tally], dict[str, Any]]:
    """Fuzz ``routes``; returns their tallies and what the services did (exit codes, tracebacks)."""
    tallies: list[Tally] = []
    with fuzz_lab(routes, logdir) as fz:
        for r in routes:
            tallies.append(fz.run(r, examples, seconds))
            print(f"{r.rel}: {tallies[-1].sent} sent, {len(tallies[-1].failures)} failures", file=sys.stderr)
        lab = fz.lab
        codes = lab.close()
        tracebacks = {name: lab.tracebacks(name) for name in lab.procs}
    return tallies, {"exit_codes": codes, "tracebacks": {k: v for k, v in tracebacks.items() if v}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=int, default=40, help="payloads per route at most (default 40)")
    ap.add_argument("--seconds", type=float, default=60.0, help="time per route at most, s (default 60)")
    ap.add_argument("--routes", default="*", help="fnmatch glob on svc/kind/name (default: every rpc and cmd)")
    ap.add_argument("--logs", type=pathlib.Path, default=None, help="keep the services' logs in this folder")
    ap.add_argument("--out", type=pathlib.Path, required=True, help="the JSON results file")
    args = ap.parse_args(argv)
    routes = fuzzable_routes(args.routes)
    if not routes:
        ap.error(f"--routes {args.routes!r} names no rpc or cmd route (python -m schemas lists them)")
    if args.logs is not None:
        args.logs.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    tallies, services = run(routes, args.examples, args.seconds, args.logs)
    done = [t for t in tallies if not t.skipped]
    errors: Counter[str] = Counter()
    for t in done:
        errors.update(t.errors)
    bad_exit = {k: v for k, v in services["exit_codes"].items() if v != 0}
    summary = {
        "routes": len(done), "not_fuzzed": [t.route for t in tallies if t.skipped],
        "sent": sum(t.sent for t in done), "valid": sum(t.valid for t in done),
        "replies": sum(t.replies for t in done), "errors": dict(sorted(errors.items())),
        "timeouts": sum(t.timeouts for t in done), "untyped": sum(t.untyped for t in done),
        "crashes": sum(t.crashes for t in done), "failures": sum(len(t.failures) for t in done),
        "tracebacks": sum(len(v) for v in services["tracebacks"].values()), "unclean_exits": bad_exit,
        "seconds": round(time.monotonic() - t0, 1),
    }
    rows = [[t.route, t.sent, t.valid, t.replies, _codes(t.errors), t.timeouts, t.untyped, t.crashes,
             len(t.failures), t.seconds] for t in done]
    write_report(args.out, summary=summary, title=f"Route fuzz: {args.examples} examples, {args.seconds:g} s per route",
                 header=["route", "sent", "valid", "replies", "errors by code", "time-outs", "untyped", "crashes",
                         "failures", "s"], rows=rows,
                 config={"examples": args.examples, "seconds": args.seconds, "routes": args.routes, "seed": SEED},
                 routes=[asdict(t) for t in tallies], services=services)
    for t in done:
        for f in t.failures[:5]:
            print(f"FAIL {t.route}: {f}", file=sys.stderr)
    ok = not summary["failures"] and not summary["tracebacks"] and not bad_exit
    return 0 if ok else 1


def _codes(errors: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(errors.items())) or "-"


if __name__ == "__main__":
    sys.exit(main())
