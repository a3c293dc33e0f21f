"""The skills shell tells the bus which plan an accepted execute goal runs (``skills/event/executing``)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator

import pytest

from bench.pour_plant import PourPlant
from schemas import skills as sk
from schemas.planner import PlanReply, PlanStats, Segment, TrajectoryPoint
from services.runtime.bus import Bus
from services.runtime.config import BusConfig
from services.runtime.local import Router, start_router, stop_process
from services.runtime.service import ServiceContext
from services.skills.service import Skills
from tests.skills.fakes import FakeLab
from tests.waits import wait_subscribed, wait_until


@pytest.fixture
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop_process(r.proc)


def test_an_accepted_execute_goal_publishes_its_plan_under_its_goal_id(router: Router) -> None:
    q0 = (0.0, -1.2, 1.4, -0.2, 1.57, 0.0)
    plan = PlanReply(points=(TrajectoryPoint(t_s=0.0, q_rad=q0), TrajectoryPoint(t_s=0.5, q_rad=q0)),
                     segments=(Segment(operator="MoveFree", start=0, end=1),),
                     stats=PlanStats(attempts=1, planning_time_s=0.0, particles=1, steps=1, satisfied_particles=1,
                                     max_tilt_deg=0.0))
    with Bus.open(BusConfig(service="skills", endpoint=router.endpoint)) as bus, \
            Bus.open(BusConfig(service="viz", endpoint=router.endpoint)) as watcher:
        seen: list[sk.Executing] = []
        done: list[sk.SkillDone] = []
        watcher.subscribe(sk.EXECUTING, seen.append)
        watcher.subscribe(sk.DONE, done.append)
        ctx = ServiceContext(bus=bus, env={}, stop=threading.Event(), log=logging.getLogger("test"))
        lab = FakeLab(PourPlant("water", seed=1))
        lab.stopped = threading.Event()  # type: ignore[attr-defined]  # the skills clear it at each goal's start
        skills = Skills(ctx, lab)  # type: ignore[arg-type]
        wait_subscribed(bus.session, bus.key(sk.EXECUTING))
        wait_subscribed(bus.session, bus.key(sk.DONE))
        accepted = skills.execute(sk.Execute(plan=plan))
        got = wait_until(lambda: seen and seen[0], 10, "the executing event")
        assert got.goal_id == accepted.goal_id and got.plan == plan
        wait_until(lambda: done, 10, "the goal's done event")
        assert done[0].goal_id == accepted.goal_id
