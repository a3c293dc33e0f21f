"""The planner service shell: ``lab/planner/rpc/plan`` and ``lab/planner/rpc/feasibility`` over the pure core.

    python -m services.planner

Environment (besides the bus variables of services.runtime.config):
    AUTOCHEM_PLANNER_PARTICLES  particles when a request asks for 0 (default 256, the measured
                                default of bench/planner.py)
    AUTOCHEM_PLANNER_MAX_STEPS  optimiser steps per attempt when a request asks for 0 (default 200)
    AUTOCHEM_PLANNER_DEVICE     cpu (default), cuda, or auto (cuda when one is visible)
    AUTOCHEM_PLANNER_BUDGET_S   the longest any plan may take (default 60); a request's own
                                ``time_budget_s`` is capped by it
    OMP_NUM_THREADS             torch threads (default 1: the services share two cores)

Replies: a ``PlanReply``, or an ``Error`` whose code and message name the cause: ``validation``
(the payload is not a PlanRequest: the field is named), ``invalid_request`` (a World State with
errors, a tool the goal cannot use, a retreat that does not start docked), ``unknown_object``,
``planning_failed`` (the constraint no particle satisfied), ``timeout``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

import msgspec
import torch

from schemas.base import Error
from schemas.planner import FEASIBILITY, PLAN, FeasibilityReply, PlanReply, PlanRequest
from services.planner.feasibility import check as check_feasibility
from services.planner.optimizer import OptimizerCfg
from services.planner.planner import plan
from services.runtime import ConfigError, ServiceContext, ServiceError

DEVICES = ("cpu", "cuda", "auto")
ENVIRONMENT: tuple[tuple[str, str], ...] = (
    ("AUTOCHEM_PLANNER_PARTICLES", "particles when a request asks for 0 (default 256)"),
    ("AUTOCHEM_PLANNER_MAX_STEPS", "optimiser steps per attempt when a request asks for 0 (default 200)"),
    ("AUTOCHEM_PLANNER_DEVICE", "cpu (default), cuda, or auto (cuda when one is visible)"),
    ("AUTOCHEM_PLANNER_BUDGET_S", "the longest any plan may take, s; caps a request's own budget (default 60)"),
    ("AUTOCHEM_PLANNER_CAPTURE", "a JSONL file that keeps every failed request, for replay (default: off)"),
    ("OMP_NUM_THREADS", "torch threads (default 1: the services share the cores)"),
)
"""The variables of the module docstring, for ``python -m services.planner --help``."""
MAX_PARTICLES = 8192  # a request for more would take the process's memory, not make a better plan


@dataclass(frozen=True)
class PlannerConfig:
    """The service's typed config (the variables of the module docstring); ``device`` is resolved
    (cpu or cuda)."""

    # particles of a request that asks for 0: the optimiser's default
    particles: int = OptimizerCfg().particles
    # Adam steps per attempt of a request that asks for 0: the optimiser's default
    max_steps: int = OptimizerCfg().max_steps
    # where the search's tensors live: cpu unless a GPU is asked for (the tests run on the CPU)
    device: str = "cpu"
    # s: the longest any plan may take; a request's own ``time_budget_s`` is capped by it
    budget_s: float = 60.0
    # torch threads (OMP_NUM_THREADS): 1, since the services share two cores
    threads: int = 1

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> PlannerConfig:
        """Parse the variables of the module docstring. Raises ConfigError naming the variable."""

        def num(name: str, default: str, tp: type[int] | type[float], lo: float, hi: float) -> float:
            raw = env.get(name, default)
            try:
                v = tp(raw)
            except ValueError:
                raise ConfigError(f"{name}={raw!r} is not {'an integer' if tp is int else 'a number'}") from None
            if not lo <= v <= hi:
                raise ConfigError(f"{name}={raw!r} is out of range [{lo:g}, {hi:g}]")
            return v

        device = env.get("AUTOCHEM_PLANNER_DEVICE", "cpu").strip().lower()
        if device not in DEVICES:
            raise ConfigError(f"AUTOCHEM_PLANNER_DEVICE={device!r} is not a device; choices: {', '.join(DEVICES)}")
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        elif device == "cuda" and not torch.cuda.is_available():
            raise ConfigError("AUTOCHEM_PLANNER_DEVICE=cuda, but torch sees no CUDA device here")
        return cls(
            particles=int(num("AUTOCHEM_PLANNER_PARTICLES", str(cls.particles), int, 1, MAX_PARTICLES)),
            max_steps=int(num("AUTOCHEM_PLANNER_MAX_STEPS", str(cls.max_steps), int, 1, 100_000)),
            device=device,
            budget_s=num("AUTOCHEM_PLANNER_BUDGET_S", str(cls.budget_s), float, 0.1, 3600.0),
            threads=int(num("OMP_NUM_THREADS", "1", int, 1, 256)),
        )


class PlannerCore:
    """``plan`` as a method: PlanRequest -> PlanReply, or ServiceError carrying the planner's Error.

    Plans run one at a time (a lock): the bus has several rpc workers, and two searches sharing
    the cores would each take twice as long."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        self.opt = OptimizerCfg(particles=config.particles, max_steps=config.max_steps, device=config.device)
        self._lock = threading.Lock()

    def plan(self, req: PlanRequest) -> PlanReply:
        for fld, v, lo, hi in (
            ("particles", req.particles, 0, MAX_PARTICLES),
            ("max_steps", req.max_steps, 0, 100_000),
            ("max_tilt_deg", req.max_tilt_deg, 1e-6, 90.0),
            ("time_budget_s", req.time_budget_s, 1e-3, float("inf")),
        ):
            if not lo <= v <= hi:
                raise ServiceError(
                    Error(code="invalid_request", field=fld, message=f"{fld}={v} is out of range [{lo:g}, {hi:g}]")
                )
        budget = min(req.time_budget_s, self.config.budget_s)
        with self._lock:
            r = plan(msgspec.structs.replace(req, time_budget_s=budget), self.opt)
        if isinstance(r, Error):
            raise ServiceError(r)
        return r

    def feasibility(self, req: PlanRequest) -> FeasibilityReply:
        """The cheap test of every block of the goal (``feasibility.check``); its budget and particles
        are not used. Waits for a plan in progress, as a second plan would."""
        with self._lock:
            r = check_feasibility(req, cfg=self.opt)
        if isinstance(r, Error):
            raise ServiceError(r)
        return r


def warm_up(core: PlannerCore) -> tuple[float, PlanReply | Error]:
    """One Move plan on a fixed scene with the service's own settings: the first plan in a process
    pays seconds of lazy imports and allocations, which a health check must not hide."""
    from services.planner.scenes import Q_HOME, random_scene

    world, goal, tool = random_scene("move", 0)
    t0 = time.perf_counter()
    cfg = replace(core.opt, max_steps=min(core.opt.max_steps, 60))
    r = plan(PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=Q_HOME, seed=0, time_budget_s=30.0), cfg)
    return time.perf_counter() - t0, r


def setup(ctx: ServiceContext) -> None:
    """Parse the config, set torch's threads, warm the planner up, then serve ``plan``."""
    cfg = PlannerConfig.from_env(ctx.env)
    torch.set_num_threads(cfg.threads)
    core = PlannerCore(cfg)
    dt, r = warm_up(core)
    if isinstance(r, Error):
        ctx.status = "degraded"
        ctx.log.error("warm-up plan failed after %.2f s: [%s] %s", dt, r.code, r.message)
    else:
        ctx.log.info("warm-up plan in %.2f s", dt)
    ctx.log.info(
        "particles %d, max_steps %d, device %s, budget %.0f s, threads %d",
        cfg.particles,
        cfg.max_steps,
        cfg.device,
        cfg.budget_s,
        cfg.threads,
    )
    ctx.bus.serve(PLAN, core.plan)
    ctx.bus.serve(FEASIBILITY, core.feasibility)
