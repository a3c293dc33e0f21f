"""Start the services of ``compose.yaml`` (as ``services.compose`` reads it) as local processes: the
same system, without Docker.

For each compose service, in ``depends_on`` order, the launcher runs its ``command`` with its
``environment``, after three rewrites that turn a container network into one machine:
- endpoints: ``tcp/<service>:<port>`` becomes ``tcp/127.0.0.1:<port>`` (and ``tls/`` likewise), a
  listen address ``0.0.0.0`` becomes ``publish_host`` (127.0.0.1 unless AUTOCHEM_ROUTER_PUBLISH
  says otherwise), and the router's port can be moved (``port=``) so that a test never collides
  with a live system;
- volumes: a bind mount ``./recordings:/data`` maps ``/data`` in arguments and environment values
  to the local folder (created if missing);
- ``python`` becomes this interpreter.
Before the router starts, the certificates folder that compose mounts at ``/certs`` gets what is
missing (``services.certs.ensure_certs``): a local CA and one certificate per identity.
Values are interpolated from this process's environment as Docker Compose does (``${VAR:-default}``
yields to a VAR set in the shell, a plain value does not), and services of a compose profile
(``profiles:``) are left out unless asked for (``profiles=``).
A dependent starts once its dependencies are healthy (their compose healthcheck, run locally)
or started, as their ``condition`` says. Output lines are prefixed with the service name.
Stopping sends SIGTERM in reverse start order, then SIGKILL after a grace period. On Linux each
service also gets SIGTERM from the kernel when the launcher dies without stopping it (killed,
or a test runner's time-out): a dead launcher leaves no system running on its port.
"""

from __future__ import annotations

import ctypes
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import IO

from schemas.launcher import WatchedService
from services.certs import IDENTITIES, ensure_certs
from services.compose import (
    COMPOSE,
    ComposeError,
    LocalRewrite,
    ServiceSpec,
    load_compose,
    start_order,
)
from services.health_watch import HealthWatch, Policy, WatchConfig
from services.launcher_env import inherited
from services.launcher_status import StatusBus
from services.runtime.config import BusConfig, TlsIdentity
from services.runtime.log import escape

ROUTER_PORT = 7447
WATCH_TICK_S = 0.5


PR_SET_PDEATHSIG = 1  # prctl(2)


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the thread that started it exits (Linux)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class _Proc:
    spec: ServiceSpec
    popen: subprocess.Popen[bytes]
    started: float
    lines: list[str] = field(default_factory=list)


class Launcher:
    """Runs a compose file's services locally. Use as a context manager, or call start()/stop().

    port: the local router port (default 7447); only: start just these services (and what they
    depend on); env: extra environment for every service (overrides compose); echo: print service
    output prefixed by name; log_dir: also write each service's output to ``<log_dir>/<svc>.log``;
    publish_host: the address the router listens on where compose says every interface (loopback
    by default: reaching it from the network is a choice, AUTOCHEM_ROUTER_PUBLISH).
    profiles: the compose profiles whose services also run.

    watch: the health watch's settings (``services.health_watch``; defaults from compose).

    A service's environment is the allow-listed part of this process's (``services.launcher_env``),
    then compose's ``environment:`` (interpolated from this process's, so a ``${VAR:-default}`` there
    yields to the shell), then ``env``.
    """

    def __init__(self, compose: pathlib.Path = COMPOSE, *, port: int = ROUTER_PORT, only: Sequence[str] = (),
                 env: Mapping[str, str] | None = None, echo: bool = True, data_dir: pathlib.Path | None = None,
                 health_timeout_s: float = 60.0, out: IO[str] | None = None, profiles: Sequence[str] = (),
                 publish_host: str = "127.0.0.1", watch: WatchConfig | None = None) -> None:
        self.specs = load_compose(compose, profiles=profiles)
        unknown = [s for s in only if s not in self.specs]
        if unknown:
            raise ComposeError(f"unknown service(s) {', '.join(unknown)}; compose has: {', '.join(self.specs)}")
        wanted = set(only) if only else set(self.specs)
        for n in list(wanted):
            wanted |= self._deps(n)
        self.order = [n for n in start_order(self.specs) if n in wanted]
        self.base_dir = compose.resolve().parent
        self.data_dir = data_dir
        self.port = port
        self.publish_host = publish_host
        self.extra_env = dict(env or {})
        self.echo = echo
        self.health_timeout_s = health_timeout_s
        self.out = out or sys.stdout
        self.procs: dict[str, _Proc] = {}
        self._lock = threading.Lock()
        self._stopping = False
        self.watch_cfg = watch or WatchConfig()
        self.health: HealthWatch | None = None
        self._checks: dict[str, Future[tuple[bool, str]]] = {}
        self._pool: ThreadPoolExecutor | None = None
        self._watched: tuple[WatchedService, ...] = ()

    def _deps(self, n: str) -> set[str]:
        out: set[str] = set()
        for d in self.specs[n].depends_on:
            out |= {d} | self._deps(d)
        return out

    def rewrite_for(self, spec: ServiceSpec) -> LocalRewrite:
        vols = []
        for host, cont in spec.volumes:
            if self.data_dir is not None:
                local = self.data_dir / pathlib.Path(host).name
            else:
                local = (self.base_dir / host).resolve()
            local.mkdir(parents=True, exist_ok=True)
            vols.append((cont, str(local)))
        return LocalRewrite(frozenset(self.specs), {ROUTER_PORT: self.port}, tuple(vols), self.publish_host)

    def environment(self, spec: ServiceSpec) -> dict[str, str]:
        rw = self.rewrite_for(spec)
        env = inherited(os.environ, spec.passthrough)
        env.update({k: rw.value(v) for k, v in spec.environment.items()})
        env.update(self.extra_env)
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def _say(self, name: str, line: str) -> None:
        if self.echo:
            with self._lock:
                self.out.write(f"{name:<11}| {line}\n")
                self.out.flush()

    def _spawn(self, spec: ServiceSpec) -> _Proc:
        cmd = self.rewrite_for(spec).command(spec.command)
        p = subprocess.Popen(cmd, env=self.environment(spec), cwd=self.base_dir, stdin=subprocess.DEVNULL,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                             preexec_fn=_die_with_parent)
        proc = _Proc(spec, p, time.monotonic())
        threading.Thread(target=self._pump, args=(proc,), daemon=True).start()
        return proc

    def _pump(self, proc: _Proc) -> None:
        assert proc.popen.stdout is not None
        for raw in proc.popen.stdout:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            proc.lines.append(line)
            del proc.lines[:-200]
            self._say(proc.spec.name, line)
        rc = proc.popen.wait()
        if not self._stopping:
            self._say(proc.spec.name, f"exited with code {rc}")

    def healthy(self, name: str) -> bool:
        """Run the service's healthcheck once, locally. A service without one is healthy while it runs."""
        return self.check_health(name)[0]

    def check_health(self, name: str) -> tuple[bool, str]:
        """(healthy, why not): the healthcheck's last output line when it fails."""
        spec = self.specs[name]
        proc = self.procs.get(name)
        if proc is None or proc.popen.poll() is not None:
            return False, "not running"
        if spec.healthcheck is None:
            return True, ""
        rw = self.rewrite_for(spec)
        try:
            r = subprocess.run(rw.command(spec.healthcheck.test), env=self.environment(spec), cwd=self.base_dir,
                               capture_output=True, timeout=spec.healthcheck.timeout_s + 5)
        except subprocess.TimeoutExpired:
            return False, f"the healthcheck ran past {spec.healthcheck.timeout_s + 5:g} s"
        if r.returncode == 0:
            return True, ""
        text = (r.stderr or r.stdout).decode("utf-8", "replace").strip().splitlines()
        # the probe's last line can quote a service's own Error text: escaped, it stays one log line
        return False, escape(text[-1][:200]) if text else f"the healthcheck exited with code {r.returncode}"

    def wait_healthy(self, name: str, timeout_s: float | None = None) -> None:
        """Block until ``name`` passes its healthcheck. Raises RuntimeError with its last output lines."""
        deadline = time.monotonic() + (timeout_s or self.health_timeout_s)
        while time.monotonic() < deadline:
            proc = self.procs[name]
            if proc.popen.poll() is not None:
                tail = "\n".join(proc.lines[-15:])
                raise RuntimeError(f"{name} exited with code {proc.popen.returncode} before it was healthy:\n{tail}")
            if self.healthy(name):
                return
            time.sleep(0.2)
        raise RuntimeError(f"{name} was not healthy within {timeout_s or self.health_timeout_s:g} s")

    def certs_dir(self) -> pathlib.Path | None:
        """The local certificates folder: the router's AUTOCHEM_CERTS_DIR, rewritten (None without)."""
        router = self.specs.get("router")
        where = router.environment.get("AUTOCHEM_CERTS_DIR") if router is not None else None
        return pathlib.Path(self.rewrite_for(router).value(where)) if router is not None and where else None

    def prepare_certs(self) -> None:
        """Create the certificates that are missing: every built-in identity and every compose service."""
        folder = self.certs_dir()
        if folder is not None:
            issued = ensure_certs(folder, tuple(dict.fromkeys(IDENTITIES + tuple(self.specs))))
            if issued:
                self._say("launcher", f"created certificates in {folder} for {', '.join(issued)}")

    def bus_config(self, identity: str, service: str | None = None) -> BusConfig:
        """How a process on this machine joins this system as ``identity`` (mutual TLS when compose
        mounts certificates), e.g. a test or the demo acting as the executive or the operator."""
        folder = self.certs_dir()
        tls = TlsIdentity(identity, folder.resolve()) if folder is not None else None
        scheme = "tls" if tls is not None else "tcp"
        return BusConfig(service=service or identity, endpoint=f"{scheme}/127.0.0.1:{self.port}", tls=tls)

    def start(self) -> None:
        """Start every service in dependency order, waiting on the conditions compose states."""
        self.prepare_certs()
        for name in self.order:
            spec = self.specs[name]
            for dep, cond in spec.depends_on.items():
                if cond == "service_healthy":
                    self.wait_healthy(dep)
            self._say("launcher", f"starting {name}: {' '.join(spec.command)}")
            self.procs[name] = self._spawn(spec)

    def wait_all_healthy(self) -> None:
        for name in self.order:
            self.wait_healthy(name)

    def stop(self, grace_s: float = 10.0) -> dict[str, int]:
        """SIGTERM in reverse order, SIGKILL what is left after ``grace_s``. Returns exit codes."""
        self._stopping = True
        for proc in self.procs.values():  # a stopped (SIGSTOP) process takes SIGTERM only once continued
            if proc.popen.poll() is None:
                try:
                    os.killpg(proc.popen.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
        for name in reversed(list(self.procs)):
            p = self.procs[name].popen
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
            try:
                p.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self._say("launcher", f"{name} ignored SIGTERM for {grace_s:g} s; killing it")
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        return {n: pr.popen.returncode for n, pr in self.procs.items()}

    def watch(self, stop: threading.Event, clock: Callable[[], float] = time.monotonic) -> None:
        """Until ``stop`` is set: run the health watch (``watch_once``) every WATCH_TICK_S, and serve
        and publish its state on the bus (``services.launcher_status``) when a router is among the
        services."""
        root = self.extra_env.get("AUTOCHEM_BUS_ROOT", os.environ.get("AUTOCHEM_BUS_ROOT", "lab"))
        cfg = replace(self.bus_config("launcher"), root=root, connect_timeout_s=5.0)
        status = StatusBus.open(cfg, self.watch_state) if "router" in self.procs else None
        try:
            while not stop.wait(WATCH_TICK_S):
                self.watch_once(clock())
                if status is not None and self.health is not None and self.health.changed:
                    self.health.changed = False
                    status.publish()
        finally:
            if status is not None:
                status.close()
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)

    def watch_state(self) -> tuple[WatchedService, ...]:
        """The health watch's view of every started service, in start order, as of its last pass (an
        immutable copy: the status rpc reads it from a bus thread)."""
        return self._watched

    def _start_watch(self, now: float) -> HealthWatch:
        policies = {}
        for name in self.procs:
            spec = self.specs[name]
            hc = spec.healthcheck
            policies[name] = Policy(spec.restart, hc is not None, hc.start_period_s if hc else 0.0)
        self._pool = ThreadPoolExecutor(max_workers=max(len(policies), 1), thread_name_prefix="healthcheck")
        return HealthWatch(self.watch_cfg, policies, now, lambda line: self._say("launcher", line))

    def watch_once(self, now: float, *, block: bool = False) -> None:
        """One pass of the health watch at time ``now`` (s, any monotonic origin): restart services that
        exited (per their compose ``restart``, with back-off), start the healthchecks that are due,
        and act on the ones that ended (kill and restart a service that failed too many in a row).
        Healthchecks run on threads; ``block`` waits for the ones it starts (tests)."""
        if self._stopping:
            return
        if self.health is None:
            self.health = self._start_watch(now)
        hw = self.health
        for name, proc in list(self.procs.items()):
            rc = proc.popen.poll()
            if rc is not None:
                self._checks.pop(name, None)
                if hw.on_exit(name, rc, now) == "restart":
                    self._restart(name, now, kill=False)
                continue
            hw.running(name, now, proc.popen.pid)
            fut = self._checks.get(name)
            if fut is not None and fut.done():
                del self._checks[name]
                ok, why = fut.result()
                if hw.on_check(name, ok, now, why) == "restart":
                    self._restart(name, now, kill=True)
                elif hw.state_of(name) == "exhausted":
                    self._kill(name)
                continue
            if fut is None and hw.check_due(name, now) and self._pool is not None:
                hw.on_check_started(name, now)
                self._checks[name] = self._pool.submit(self.check_health, name)
        if block:
            for fut in list(self._checks.values()):
                fut.result()
        self._watched = hw.snapshot()

    def _kill(self, name: str) -> None:
        """SIGKILL a service's process group (a hung or stopped process ignores SIGTERM) and reap it."""
        p = self.procs[name].popen
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()

    def _restart(self, name: str, now: float, *, kill: bool) -> None:
        if kill:
            self._kill(name)
        new = self._spawn(self.specs[name])
        self.procs[name] = new
        assert self.health is not None
        self.health.restarted(name, now, new.popen.pid)

    def __enter__(self) -> Launcher:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
