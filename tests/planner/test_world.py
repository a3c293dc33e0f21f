"""Perception's World State as the planner takes it: refusals naming the object, the stir bar's
home, vessel facts from the registry, per-object collision margins."""

from __future__ import annotations

from dataclasses import replace

import msgspec
import pytest
import torch

from models import load_labware
from schemas.base import Error, Pose
from schemas.perception import Primitive
from schemas.planner import STIR_BAR_ID, PlanRequest, StirGoal, TransferGoal
from services.planner.optimizer import OptimizerCfg
from services.planner.planner import plan
from services.planner.scenes import Q_HOME, labware_object, random_scene, world_state
from services.planner.world import RequestError, build_world, exact_where_touching, object_by_id, scene_from_request

torch.set_num_threads(1)
CFG = replace(OptimizerCfg(), particles=32, max_steps=20)


def test_a_world_state_with_errors_is_refused_naming_the_object() -> None:
    world, goal, tool = random_scene("transfer", 0)
    lost = Error(code="unavailable", object_id="flask_C", message="flask_C: neither camera saw it at the boundary")
    bad = msgspec.structs.replace(world, errors=(lost,))
    r = plan(PlanRequest(world=bad, goal=goal, tool=tool, q_start_rad=Q_HOME), CFG)
    assert isinstance(r, Error)
    assert (r.code, r.object_id, r.field, r.service) == ("invalid_request", "flask_C", "world.errors", "planner")
    assert "flask_C" in r.message and "neither camera" in r.message


def test_a_goal_object_missing_from_the_world_state_is_unknown_object() -> None:
    world, _, tool = random_scene("transfer", 0)
    goal = TransferGoal(from_vessel="beaker_A", to_vessel="vial_Q")
    r = plan(PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=Q_HOME), CFG)
    assert isinstance(r, Error)
    assert (r.code, r.object_id, r.field) == ("unknown_object", "vial_Q", "goal.to_vessel")
    assert "beaker_A" in r.message  # it lists what the World State does hold


def test_the_untagged_stir_bar_comes_from_its_registered_home() -> None:
    world, goal, tool = random_scene("stir", 0)
    assert STIR_BAR_ID not in {o.id for o in world.objects}
    bar = object_by_id(scene_from_request(world, goal, tool), STIR_BAR_ID)
    reg = load_labware().stir_bar
    assert bar.pose.position_m == (reg.home_m[0], reg.home_m[1], reg.radius_m)  # lying on the table
    assert bar.size_m == pytest.approx((2 * (reg.half_length_m + reg.radius_m), 2 * reg.radius_m, 2 * reg.radius_m))
    # a World State that lists the bar wins over the registry's home
    listed = msgspec.structs.replace(
        labware_object("beaker_C", 0.6, -0.27, 0.0, True),
        id=STIR_BAR_ID,
        kind="stir_bar",
        pose=Pose(position_m=(0.6, -0.27, 0.004)),
        primitive=Primitive(kind="box", size_m=(0.033, 0.008, 0.008)),
    )
    w2 = world_state((*world.objects, listed), tool)
    assert object_by_id(scene_from_request(w2, goal, tool), STIR_BAR_ID).pose.position_m == (0.6, -0.27, 0.004)
    # another stir-bar id than the registry's is not invented
    with pytest.raises(RequestError) as e:
        scene_from_request(world, StirGoal(vessel="flask_A", stir_bar="stir_bar_2"), tool)
    err = e.value.error
    assert (err.code, err.object_id, err.field) == ("unknown_object", "stir_bar_2", "goal.stir_bar")


def test_vessel_openings_come_from_the_registry_and_margins_from_the_world_state() -> None:
    world, goal, tool = random_scene("transfer", 1)
    scene = scene_from_request(world, goal, tool)
    kinds = load_labware().kinds
    for o in world.objects:
        b = object_by_id(scene, o.id)
        assert b.opening_radius_m == kinds[o.kind].opening_radius_m
        assert b.inflate_m == (0.0 if o.is_target else 0.01)
    distractor = next(o for o in world.objects if not o.is_target)
    wt = build_world(scene, dtype=torch.float64)
    j = wt.names.index(distractor.id) - len(wt.box_half) - 1  # cylinders follow the table and boxes
    assert float(wt.cyl_radius[j]) == pytest.approx(distractor.primitive.radius_m + 0.01)
    # a point 5 mm outside the true wall is 5 mm inside the inflated obstacle
    x, y, z = distractor.pose.position_m
    p = torch.tensor([[x + distractor.primitive.radius_m + 0.005, y, z]], dtype=torch.float64)
    assert float(wt.signed_distance(p)[0, wt.names.index(distractor.id)]) == pytest.approx(-0.005, abs=1e-9)


def test_objects_the_start_already_reaches_into_are_planned_with_their_exact_shape() -> None:
    # beaker_C (a non-target, 10 mm margin) at x = 0.45; a 20 mm sphere whose surface is 5 mm from
    # the beaker's side is inside its margin, one 15 mm away is not, and the target has no margin
    objs = (labware_object("beaker_C", 0.45, 0.0, 0.0, False), labware_object("beaker_A", 0.3, 0.2, 0.0, True))
    scene = scene_from_request(world_state(objs, "two_finger"), TransferGoal(from_vessel="beaker_A", to_vessel="beaker_C"),
                               "two_finger")
    c = object_by_id(scene, "beaker_C")
    assert c.inflate_m == pytest.approx(0.01)
    z = c.pose.position_m[2]
    r = torch.tensor([0.02])
    inside = torch.tensor([[0.45 + c.radius_m + 0.005 + 0.02, 0.0, z]])
    outside = torch.tensor([[0.45 + c.radius_m + 0.015 + 0.02, 0.0, z]])
    same, none = exact_where_touching(scene, outside, r)
    assert none == () and same is scene
    fixed, near = exact_where_touching(scene, inside, r)
    assert near == ("beaker_C",)
    assert object_by_id(fixed, "beaker_C").inflate_m == 0.0
    assert object_by_id(fixed, "beaker_A") == object_by_id(scene, "beaker_A")
