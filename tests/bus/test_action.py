"""The action pattern: accepted at once, one done event per goal, busy refusal, and time-outs."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from schemas.base import Error
from schemas.skills import DONE, STIR, Accepted, SkillDone, SkillResult, StirGoal
from services.runtime.action import ActionClient, ActionRunner
from services.runtime.bus import Bus, RpcError, ServiceError
from services.runtime.config import BusConfig, zenoh_config
from tests.waits import wait_until


def done(goal_id: str, skill: str, error: Error | None, result: Any) -> SkillDone:
    return SkillDone(goal_id=goal_id, skill=skill, ok=error is None, error=error,
                     result=SkillResult(reached=result) if result is not None else SkillResult())


@pytest.fixture
def buses() -> Iterator[tuple[Bus, Bus]]:
    session = zenoh.open(zenoh_config(BusConfig(service="t", mode="peer")))
    server = Bus.on_session(session, BusConfig(service="skills", mode="peer"))
    client = Bus.on_session(session, BusConfig(service="executive", mode="peer"))
    yield server, client
    client.close()
    server.close()
    session.close()


def test_goal_is_accepted_at_once_and_done_arrives_once(buses: tuple[Bus, Bus]) -> None:
    server, client = buses
    runner = ActionRunner(server, DONE, done)
    release = threading.Event()

    def stir(req: StirGoal) -> Accepted:
        def work() -> float:
            release.wait(5)
            if req.rpm > 1000:
                raise ServiceError(Error(code="execution_failed", message="stirrer stalled"))
            return req.rpm
        return Accepted(goal_id=runner.start(work, name="stir"), skill="stir")

    server.serve(STIR, stir)
    dones: list[SkillDone] = []
    client.subscribe(DONE, dones.append)
    actions = ActionClient(client, DONE)
    out: dict[str, SkillDone] = {}
    t = threading.Thread(target=lambda: out.setdefault("a", actions.run(STIR, StirGoal(vessel="f", rpm=300, time_s=1),
                                                                       timeout_s=5)))
    t.start()
    wait_until(lambda: runner.running is not None, timeout_s=5, what="the first goal to start")
    with pytest.raises(RpcError, match="busy with goal"):  # one goal at a time
        client.call(STIR, StirGoal(vessel="f", rpm=200, time_s=1))
    release.set()
    t.join(5)
    assert out["a"].ok and out["a"].result.reached == 300
    failed = actions.run(STIR, StirGoal(vessel="f", rpm=1200, time_s=1), timeout_s=5)
    assert not failed.ok and failed.error is not None and failed.error.message == "stirrer stalled"
    # A marker on the runner's own publisher: every done it sent before arrives before the marker.
    server.publish(DONE, done("marker", "stir", None, None))
    wait_until(lambda: any(d.goal_id == "marker" for d in dones), timeout_s=5, what="the marker done")
    goals = [d for d in dones if d.goal_id != "marker"]
    assert len(goals) == 2 and len({d.goal_id for d in goals}) == 2
    assert dones[-1].goal_id == "marker"


def test_a_goal_that_never_finishes_times_out(buses: tuple[Bus, Bus]) -> None:
    server, client = buses
    runner = ActionRunner(server, DONE, done)
    stop = threading.Event()
    server.serve(STIR, lambda r: Accepted(goal_id=runner.start(lambda: stop.wait(10), name="stir"), skill="stir"))
    with pytest.raises(RpcError) as exc:
        ActionClient(client, DONE).run(STIR, StirGoal(vessel="f", rpm=1, time_s=1), timeout_s=0.5)
    assert exc.value.error.code == "timeout" and "did not finish within 0.5 s" in exc.value.error.message
    stop.set()
