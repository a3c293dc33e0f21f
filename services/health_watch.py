"""The launcher's health watch: after start-up, what to do about a service that hangs or keeps dying.

A pure state machine over (service, event, time); the launcher runs the healthchecks and the
processes and tells it what happened, and it answers whether to restart. Time is an argument, so
tests drive it with a fake clock.

- A service's compose healthcheck runs every ``interval_s`` (30 s: compose's own 5 s interval is
  for start-up, and nine probe processes every 5 s would take a small machine's cores); ``failures``
  failed checks in a row (3) make it hung, and it is killed and restarted. Failures inside its
  compose ``start_period`` after a (re)start do not count.
- A service that exits is restarted per its compose ``restart`` policy, after a back-off of
  ``2**restarts`` s (at most ``backoff_max_s``).
- Every restart, for either reason, spends one of ``budget`` restarts. A service that then stays
  healthy for ``stable_s`` gets its whole budget back. When the budget is spent the launcher gives
  the service up: it says so in its log, and ``python -m services ps`` shows it as ``exhausted``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

from schemas.launcher import WatchedService, WatchState

Action = Literal["none", "restart"]


class WatchConfigError(ValueError):
    """A health watch setting is malformed; the message names the variable."""


@dataclass(frozen=True)
class WatchConfig:
    """interval_s: how often each healthcheck runs, s; failures: failed checks in a row that make a
    service hung; stable_s: healthy this long after a restart gives the budget back, s; budget: restarts a service
    gets; backoff_max_s: the longest wait before restarting a service that exited, s."""

    interval_s: float = 30.0
    failures: int = 3
    stable_s: float = 120.0
    budget: int = 5
    backoff_max_s: float = 10.0

    def __post_init__(self) -> None:
        if self.interval_s <= 0:
            raise WatchConfigError(f"AUTOCHEM_HEALTH_INTERVAL_S must be > 0, got {self.interval_s}")
        if self.failures < 1:
            raise WatchConfigError(f"AUTOCHEM_HEALTH_FAILURES must be >= 1, got {self.failures}")
        if self.stable_s <= 0:
            raise WatchConfigError(f"AUTOCHEM_HEALTH_STABLE_S must be > 0, got {self.stable_s}")
        if self.budget < 0:
            raise WatchConfigError(f"AUTOCHEM_RESTART_BUDGET must be >= 0, got {self.budget}")

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> WatchConfig:
        """From AUTOCHEM_HEALTH_INTERVAL_S, AUTOCHEM_HEALTH_FAILURES, AUTOCHEM_HEALTH_STABLE_S and
        AUTOCHEM_RESTART_BUDGET (each optional). Raises WatchConfigError naming the variable."""

        def num(name: str, kind: Callable[[str], float | int]) -> float | int | None:
            text = env.get(name, "").strip()
            if not text:
                return None
            try:
                return kind(text)
            except ValueError:
                raise WatchConfigError(f"{name}={text!r} is not a {'whole ' if kind is int else ''}number") from None

        interval, failures = num("AUTOCHEM_HEALTH_INTERVAL_S", float), num("AUTOCHEM_HEALTH_FAILURES", int)
        stable, budget = num("AUTOCHEM_HEALTH_STABLE_S", float), num("AUTOCHEM_RESTART_BUDGET", int)
        d = cls()
        return cls(interval_s=d.interval_s if interval is None else float(interval),
                   failures=d.failures if failures is None else int(failures),
                   stable_s=d.stable_s if stable is None else float(stable),
                   budget=d.budget if budget is None else int(budget))


@dataclass(frozen=True)
class Policy:
    """What compose says about one service: its restart policy, whether it has a healthcheck, and the
    healthcheck's start period (s after a (re)start in which failures do not count)."""

    restart: str
    has_check: bool = False
    start_period_s: float = 0.0


@dataclass
class _State:
    policy: Policy
    state: WatchState = "running"
    restarts: int = 0
    failures: int = 0
    detail: str = ""
    started_at: float = 0.0
    last_check_at: float | None = None
    exited_at: float | None = None
    healthy_since: float | None = None
    pid: int = 0


class HealthWatch:
    """Decides restarts for the services in ``policies`` (module docstring); ``say`` gets each decision
    as one log line, and ``changed`` is set whenever a service's state changes."""

    def __init__(self, cfg: WatchConfig, policies: Mapping[str, Policy], now: float,
                 say: Callable[[str], None]) -> None:
        self.cfg = cfg
        self._say = say
        self._s = {n: _State(p, started_at=now, healthy_since=now) for n, p in policies.items()}
        self.changed = True

    def _set(self, name: str, state: WatchState, detail: str) -> None:
        s = self._s[name]
        if (s.state, s.detail) != (state, detail):
            s.state, s.detail = state, detail
            self.changed = True

    def check_due(self, name: str, now: float) -> bool:
        """Whether ``name``'s healthcheck should run now."""
        s = self._s[name]
        if not s.policy.has_check or s.state in ("exhausted", "stopped", "restarting"):
            return False
        return s.last_check_at is None or now - s.last_check_at >= self.cfg.interval_s

    def on_check_started(self, name: str, now: float) -> None:
        """A healthcheck of ``name`` starts now (the interval counts from here)."""
        self._s[name].last_check_at = now

    def on_check(self, name: str, ok: bool, now: float, why: str = "") -> Action:
        """A healthcheck of ``name`` ended. Returns ``restart`` when it now counts as hung."""
        s = self._s[name]
        if s.state in ("exhausted", "stopped", "restarting"):
            return "none"
        if ok:
            s.failures = 0
            if s.healthy_since is None:
                s.healthy_since = now
            self._set(name, "running", s.detail if s.state == "running" else "healthy")
            return self._maybe_reset(name, now)
        if now - s.started_at < s.policy.start_period_s:
            return "none"
        s.failures += 1
        s.healthy_since = None
        limit = self.cfg.failures
        self._set(name, "unhealthy", f"{s.failures} of {limit} healthchecks failed in a row: {why or 'no answer'}")
        if s.failures < limit or s.policy.restart in ("no", ""):
            return "none"
        return self._spend(name, now, f"{s.failures} healthchecks failed in a row ({why or 'no answer'})")

    def on_exit(self, name: str, rc: int, now: float) -> Action:
        """``name``'s process has exited with ``rc`` (seen at ``now``). Returns ``restart`` when its
        back-off has passed and its policy and budget allow one."""
        s = self._s[name]
        if s.state in ("exhausted", "stopped"):
            return "none"
        if s.exited_at is None:
            s.exited_at = now
        if s.policy.restart in ("no", "") or (s.policy.restart == "on-failure" and rc == 0):
            self._set(name, "stopped", f"exited with code {rc}; restart policy {s.policy.restart or 'no'}")
            return "none"
        if s.restarts >= self.cfg.budget:
            return self._spend(name, now, f"exited with code {rc}")
        self._set(name, "restarting", f"exited with code {rc}")
        if now - s.exited_at < min(2 ** s.restarts, self.cfg.backoff_max_s):
            return "none"
        return self._spend(name, now, f"exited with code {rc}")

    def _spend(self, name: str, now: float, why: str) -> Action:
        s = self._s[name]
        if s.restarts >= self.cfg.budget:
            self._set(name, "exhausted", f"gave up: {why}; its restart budget of {self.cfg.budget} is spent")
            self._say(f"GAVE UP on {name}: {why}, and its {self.cfg.budget} restarts are spent; it stays "
                      f"down until the launcher is restarted")
            return "none"
        self._say(f"restarting {name} ({why}; restart {s.restarts + 1} of {self.cfg.budget})")
        return "restart"

    def restarted(self, name: str, now: float, pid: int) -> None:
        """The launcher has started ``name`` again (after a ``restart`` answer)."""
        s = self._s[name]
        s.restarts += 1
        s.failures = 0
        s.started_at = now
        s.exited_at = None
        s.last_check_at = None
        s.healthy_since = None if s.policy.has_check else now
        s.pid = pid
        self._set(name, "starting", f"restart {s.restarts} of {self.cfg.budget}")

    def running(self, name: str, now: float, pid: int) -> Action:
        """``name`` is running (its process has not exited); a service without a healthcheck counts as
        healthy while it runs. Returns ``none`` (budget resets are the only effect)."""
        s = self._s[name]
        s.pid = pid
        if not s.policy.has_check and s.state == "starting":
            self._set(name, "running", s.detail)
        return "none" if s.policy.has_check else self._maybe_reset(name, now)

    def _maybe_reset(self, name: str, now: float) -> Action:
        s = self._s[name]
        if s.restarts and s.healthy_since is not None and now - s.healthy_since >= self.cfg.stable_s:
            self._say(f"{name} has been healthy for {now - s.healthy_since:.0f} s: its restart budget of "
                      f"{self.cfg.budget} is whole again ({s.restarts} used)")
            s.restarts = 0
            self._set(name, s.state, f"stable; budget reset after {now - s.healthy_since:.0f} s")
        return "none"

    def state_of(self, name: str) -> WatchState:
        return self._s[name].state

    def snapshot(self) -> tuple[WatchedService, ...]:
        """Every service's state, in the order they were given."""
        return tuple(WatchedService(name=n, state=s.state, pid=s.pid if s.state not in ("exhausted", "stopped") else 0,
                                    restarts=s.restarts, budget=self.cfg.budget, failures=s.failures, detail=s.detail)
                     for n, s in self._s.items())


def ps_lines(alive: list[str], watched: tuple[WatchedService, ...] | None) -> list[str]:
    """What ``python -m services ps`` prints: the launcher's view when it answers, else the alive list."""
    if watched is None:
        return alive or ["no service is alive"]
    w = max(len(x.name) for x in watched) if watched else 4
    out = [f"{'service':<{w}}  {'state':<10}  {'alive':<5}  {'restarts':<8}  detail"]
    for x in watched:
        flag = "  <-- GIVEN UP" if x.state == "exhausted" else ""
        on_bus = "-" if x.name == "router" else "yes" if x.name in alive else "no"  # the router has no token
        out.append(f"{x.name:<{w}}  {x.state:<10}  {on_bus:<5}  "
                   f"{x.restarts}/{x.budget:<6}  {x.detail}{flag}")
    return out
