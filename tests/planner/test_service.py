"""The planner service in its own process over a real loopback router: a Transfer round trip checked
through MuJoCo's FK, typed errors (planning_failed, unknown_object, validation), and that it keeps
serving after each; its typed config and the warm-up before ping."""

from __future__ import annotations

import json
import math
import subprocess
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest

from schemas.base import Ping
from schemas.keys import ping_route
from schemas.planner import FEASIBILITY, PLAN, MoveGoal, PlanRequest, TransferGoal
from services.planner.scenes import Q_HOME, random_scene, walled_cell
from services.planner.service import PlannerConfig
from services.runtime import ConfigError
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig
from services.runtime.local import start_router, wait_alive
from tests.conftest import Router, raw_get, spawn, stop
from tests.planner.mj import MjArm, T_of

ENV = {"AUTOCHEM_PLANNER_PARTICLES": "64", "AUTOCHEM_PLANNER_MAX_STEPS": "60", "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def served() -> Iterator[tuple[Bus, subprocess.Popen[bytes]]]:
    router: Router = start_router()
    svc = spawn("services.planner", router, **ENV)
    try:
        with Bus.open(BusConfig(service="executive", endpoint=router.endpoint)) as bus:
            wait_alive(bus, "planner", svc, timeout_s=60)
            yield bus, svc
    finally:
        code = stop(svc)
        stop(router.proc)  # before the check: a service that failed to stop must not leave the router running
    assert code == 0, "planner did not exit cleanly on SIGTERM"


def test_transfer_round_trip_keeps_the_carry_within_5_deg(served: tuple[Bus, subprocess.Popen[bytes]]) -> None:
    bus, _ = served
    world, goal, tool = random_scene("transfer", 3)
    assert isinstance(goal, TransferGoal)
    rep = bus.call(PLAN, PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=Q_HOME, seed=3), timeout_s=60)
    assert rep.stats.particles == 64  # the service's configured default
    assert [s.operator for s in rep.segments][:4] == ["MoveFree", "SidePick", "SidePick", "MoveHolding"]
    arm = MjArm(tool)
    grasp = next(s for s in rep.segments if s.operator == "SidePick" and s.holding == "")
    vessel = next(o for o in world.objects if o.id == goal.from_vessel)
    T_tcp_obj = np.linalg.inv(arm.T_tcp(rep.points[grasp.end].q_rad)) @ T_of(vessel.pose)
    worst, n = 0.0, 0
    for s in rep.segments:
        if s.holding != goal.from_vessel or s.operator == "Pour":
            continue
        for p in rep.points[s.start : s.end + 1]:
            uz = (arm.T_tcp(p.q_rad) @ T_tcp_obj)[2, 2]
            worst = max(worst, math.degrees(math.acos(min(1.0, uz))))
            n += 1
    assert n > 20 and worst <= 5.0
    assert rep.points[0].q_rad == pytest.approx(Q_HOME)


def test_an_infeasible_goal_is_planning_failed_naming_the_constraint(served: tuple[Bus, subprocess.Popen[bytes]]) -> None:
    bus, _ = served
    world, oid = walled_cell(5, "G12")
    req = PlanRequest(
        world=world,
        goal=MoveGoal(object_id=oid, cell="G12"),
        tool="three_finger",
        q_start_rad=Q_HOME,
        particles=32,
        max_steps=10,
    )
    with pytest.raises(RpcError) as e:
        bus.call(PLAN, req, timeout_s=60, request_id="req-infeasible")
    err = e.value.error
    assert (err.code, err.service, err.request_id) == ("planning_failed", "planner", "req-infeasible")
    assert "robot_world" in err.message or "held_world" in err.message
    assert "0 particles satisfied it" in err.message
    # and where: the closest particle's deepest contact is with the box that fills the cell
    assert "closest particle: the " in err.message and "mm into box_D during " in err.message, err.message
    assert err.object_id == "box_D"  # the object in the way, for the executive to move


def test_feasibility_names_the_neighbour_that_closes_the_only_grasps(
    served: tuple[Bus, subprocess.Popen[bytes]],
) -> None:
    bus, _ = served
    world, goal, tool = random_scene("transfer", 21)  # flask_D in G11 closes the side grasps of beaker_A
    rep = bus.call(FEASIBILITY, PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=Q_HOME), timeout_s=60)
    pick = rep.blocks[0]
    assert (pick.operator, pick.object_id, pick.clear, pick.freed_by) == ("pick", "beaker_A", 0, ("flask_D",))
    assert rep.blocking == ("flask_D",)
    with pytest.raises(RpcError) as e:
        bus.call(FEASIBILITY, PlanRequest(world=world, goal=MoveGoal(object_id="beaker_Z", cell="G1"), tool="suction",
                                          q_start_rad=Q_HOME), timeout_s=30)
    assert (e.value.error.code, e.value.error.object_id) == ("unknown_object", "beaker_Z")


def test_unknown_object_names_it(served: tuple[Bus, subprocess.Popen[bytes]]) -> None:
    bus, _ = served
    world, _, tool = random_scene("move", 0)
    req = PlanRequest(world=world, goal=MoveGoal(object_id="beaker_Z", cell="G1"), tool=tool, q_start_rad=Q_HOME)
    with pytest.raises(RpcError) as e:
        bus.call(PLAN, req, timeout_s=30)
    err = e.value.error
    assert (err.code, err.object_id, err.field) == ("unknown_object", "beaker_Z", "goal.object_id")


def _raw(bus: Bus, payload: bytes) -> tuple[str, dict[str, object]]:
    return raw_get(bus, bus.key(PLAN), payload, timeout_s=30)


def test_malformed_payloads_are_validation_errors_and_it_keeps_serving(
    served: tuple[Bus, subprocess.Popen[bytes]],
) -> None:
    bus, svc = served
    world, goal, tool = random_scene("move", 0)
    good = json.loads(msgspec.json.encode(PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=Q_HOME)))
    bad = dict(good, q_start_rad=[0.0, 1.0, "x", 0.0, 0.0, 0.0])  # untyped bytes, as zenoh-cli sends them
    kind, body = _raw(bus, json.dumps(bad).encode())
    assert kind == "err" and body["code"] == "validation" and body["field"] == "q_start_rad[2]"
    no_goal = {k: v for k, v in good.items() if k != "goal"}
    kind, body = _raw(bus, json.dumps(no_goal).encode())
    assert kind == "err" and body["code"] == "validation" and body["field"] == "goal"
    kind, body = _raw(bus, json.dumps(dict(good, goal={"type": "juggle"})).encode())
    assert kind == "err" and body["code"] == "validation" and "juggle" in str(body["message"])
    kind, body = _raw(bus, b"{not json")
    assert kind == "err" and body["code"] == "decode"
    kind, body = _raw(bus, json.dumps(dict(good, particles=10**6)).encode())
    assert kind == "err" and body["code"] == "invalid_request" and body["field"] == "particles"
    # still serving: ping and a real plan answer after every bad request
    assert svc.poll() is None
    assert bus.call(ping_route("planner"), Ping(payload="still"), timeout_s=5).payload == "still"
    kind, body = _raw(bus, json.dumps(good).encode())
    assert kind == "ok" and len(body["points"]) > 10  # type: ignore[arg-type]


def test_config_from_env_names_a_bad_variable() -> None:
    c = PlannerConfig.from_env({"AUTOCHEM_PLANNER_PARTICLES": "128", "AUTOCHEM_PLANNER_DEVICE": "auto"})
    assert c.particles == 128 and c.max_steps == 200 and c.budget_s == 60.0 and c.threads == 1
    assert c.device in ("cpu", "cuda")
    for env, name in (
        ({"AUTOCHEM_PLANNER_PARTICLES": "many"}, "AUTOCHEM_PLANNER_PARTICLES"),
        ({"AUTOCHEM_PLANNER_PARTICLES": "0"}, "AUTOCHEM_PLANNER_PARTICLES"),
        ({"AUTOCHEM_PLANNER_MAX_STEPS": "-3"}, "AUTOCHEM_PLANNER_MAX_STEPS"),
        ({"AUTOCHEM_PLANNER_DEVICE": "tpu"}, "AUTOCHEM_PLANNER_DEVICE"),
        ({"AUTOCHEM_PLANNER_BUDGET_S": "soon"}, "AUTOCHEM_PLANNER_BUDGET_S"),
        ({"OMP_NUM_THREADS": "0"}, "OMP_NUM_THREADS"),
    ):
        with pytest.raises(ConfigError, match=name):
            PlannerConfig.from_env(env)


def test_bad_config_exits_2_naming_the_variable() -> None:
    router = start_router()
    try:
        p = spawn("services.planner", router, AUTOCHEM_PLANNER_DEVICE="tpu")
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 2 and b"AUTOCHEM_PLANNER_DEVICE" in out
    finally:
        stop(router.proc)


def test_the_warm_up_plan_runs_before_the_service_answers(served: tuple[Bus, subprocess.Popen[bytes]]) -> None:
    """Read the log once the service has stopped: the warm-up line precedes the 'up' line (after
    which ping is served). Runs last in this module: it stops the shared service."""
    _, svc = served
    assert stop(svc) == 0
    log = svc.stdout.read().decode() if svc.stdout else ""
    warm = log.find("warm-up plan in")
    assert warm >= 0, log
    assert 0 <= warm < log.find("up: endpoint="), log
    assert "particles 64, max_steps 60, device cpu" in log
