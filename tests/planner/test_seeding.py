"""Seeding the particles: whole-chain IK branch choice, raised vias, and the self-collision broad phase."""

from __future__ import annotations

import math

import torch

from services.planner.costs import make_cost
from services.planner.robot import RobotModel
from services.planner.seeding import branch_chain, raised_via, world_clear

torch.set_num_threads(1)


def _chain() -> tuple[torch.Tensor, torch.Tensor]:
    """Two joints matter; keyframe 0 has one valid branch, keyframes 1 and 2 two each. The nearest
    next branch (1, 0) leads to a chain of 1 + 4.2 rad; through (0, 1.2) it is 1.2 + 2.0."""
    qs = torch.zeros(1, 3, 8, 6)
    qs[0, 1, 0, :2], qs[0, 1, 1, :2] = torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.2])
    qs[0, 2, 0, :2], qs[0, 2, 1, :2] = torch.tensor([0.0, 3.2]), torch.tensor([1.0, 5.0])
    valid = torch.zeros(1, 3, 8, dtype=torch.bool)
    valid[0, 0, 0] = True
    valid[0, 1:, :2] = True
    return qs, valid


def test_branch_chain_takes_the_shortest_chain_not_the_nearest_next_branch() -> None:
    qs, valid = _chain()
    branch, ok = branch_chain(qs, valid, torch.zeros(1, 3, 8))
    assert bool(ok[0])
    assert branch[0].tolist() == [0, 1, 0]


def test_branch_chain_adds_each_keyframes_branch_cost() -> None:
    # a cost of 3 rad on keyframe 1's branch 1 makes the nearest-next chain the cheaper one
    qs, valid = _chain()
    cost = torch.zeros(1, 3, 8)
    cost[0, 1, 1] = 3.0
    branch, _ = branch_chain(qs, valid, cost)
    assert branch[0].tolist() == [0, 0, 0]  # 1 + 4.2 < 1.2 + 2.0 + 3


def test_branch_chain_reports_a_keyframe_without_a_branch() -> None:
    qs = torch.zeros(2, 2, 8, 6)
    valid = torch.ones(2, 2, 8, dtype=torch.bool)
    valid[1, 1] = False
    _, ok = branch_chain(qs, valid, torch.zeros(2, 2, 8))
    assert ok.tolist() == [True, False]


def test_a_raised_via_keeps_the_wrist_pitch_and_lifts_the_upper_arm() -> None:
    kin = RobotModel("three_finger").kin
    qa = torch.tensor([0.3, -0.3, -2.0, -1.5, 1.571, 0.2])
    qb = torch.tensor([1.3, -0.9, 1.6, -1.2, 1.571, -0.4])
    mid = raised_via(qa, qb, 0.0, kin.lower, kin.upper)
    top = raised_via(qa, qb, 1.0, kin.lower, kin.upper)
    assert torch.allclose(mid, (qa + qb) / 2)
    assert math.isclose(float(top[1]), -math.pi / 2, abs_tol=1e-6) and abs(float(top[2])) < 1e-6
    assert math.isclose(float(top[1:4].sum()), float(mid[1:4].sum()), abs_tol=1e-5)
    # the raised arm's wrist is higher than the midpoint's
    def z(q: torch.Tensor) -> float:
        return float(kin.link_poses(q[None])[0, 3, 2, 3])

    assert z(top) > z(mid) + 0.2


def test_the_broad_phase_gives_the_dense_self_collision_cost_gradient_and_verdict() -> None:
    sc = make_cost("self_collision")
    for tool in ("two_finger", "three_finger", "suction"):
        r = RobotModel(tool)
        g = torch.Generator().manual_seed(3)
        q = (r.kin.lower + torch.rand(64 * 5, 6, generator=g) * (r.kin.upper - r.kin.lower)).reshape(64, 5, 6)
        C = r.centers(r.frames(q)).requires_grad_(True)
        c1, w1 = sc.terms(C, r.radii, r.pairs)
        (g1,) = torch.autograd.grad(c1.sum(), C)
        c2, w2 = sc.clustered_terms(C, r.radii, r.clusters)
        (g2,) = torch.autograd.grad(c2.sum(), C)
        assert 0 < int((w1 > 0).sum()) < 64  # some particles collide, some do not: the test can fail both ways
        assert torch.allclose(c1, c2, atol=1e-7)
        assert torch.allclose(g1, g2, atol=1e-6)
        assert torch.equal(w1 > 0, w2 > 0)
        hit = w1 > 0
        assert torch.allclose(w1[hit], w2[hit], atol=1e-7)


def test_world_clear_screens_on_the_table_first_with_the_same_verdict() -> None:
    from services.planner.evaluator import Evaluator
    from services.planner.optimizer import OptimizerCfg
    from services.planner.scenes import START_CONFIGS, random_scene
    from services.planner.skeletons import build_problem
    from services.planner.world import build_world, scene_from_request

    world, goal, tool = random_scene("transfer", 1)
    scene = scene_from_request(world, goal, tool)
    robot = RobotModel.shared(tool)
    pb = build_problem(scene, goal, tool, 64, seed=1, dtype=robot.kin.dtype, device=robot.device)
    static = build_world(scene, exclude=pb.moved, dtype=robot.kin.dtype, device=robot.device)
    ev = Evaluator(pb, robot, static, torch.tensor(START_CONFIGS["park"], dtype=robot.kin.dtype), OptimizerCfg())
    g = torch.Generator().manual_seed(0)
    q = robot.kin.lower + (robot.kin.upper - robot.kin.lower) * torch.rand(2, 1500, 6, generator=g)
    got = world_clear(ev, q)
    with torch.no_grad():
        _, worst = ev.static_terms(robot.centers(robot.frames(q.reshape(-1, 1, 6))))
    assert got.shape == (2, 1500) and torch.equal(got.reshape(-1), (worst <= 0).to(got.dtype))
    floor = ev.floor_clear(robot.centers(robot.frames(q.reshape(-1, 1, 6))))
    assert 0 < int(got.sum()) < int(floor.sum()) < q.shape[0] * q.shape[1]  # both stages turn some down
    assert RobotModel.shared(tool) is robot  # built once per tool
