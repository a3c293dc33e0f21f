"""The constrained initialisation: the table and world tests, clear-branch seeding, block conditioning."""

from __future__ import annotations

import torch

from models import load_layout
from services.planner.evaluator import Evaluator
from services.planner.ik import ik_all
from services.planner.optimizer import OptimizerCfg
from services.planner.problem import SIDE_YAWS
from services.planner.robot import RobotModel
from services.planner.scenes import Q_HOME, random_scene
from services.planner.seeding import block_clear, condition_blocks, seed_keyframes, table_clear, world_clear
from services.planner.skeletons import build_problem
from services.planner.world import build_world, object_by_id, scene_from_request

torch.set_num_threads(1)


def _setup(B: int = 512, seed: int = 15) -> Evaluator:
    world, goal, tool = random_scene("transfer", seed)
    scene = scene_from_request(world, goal, tool)
    robot = RobotModel(tool)
    pb = build_problem(scene, goal, tool, B, seed=7, dtype=torch.float32)
    return Evaluator(pb, robot, build_world(scene, exclude=pb.moved), torch.tensor(Q_HOME), OptimizerCfg())


def test_table_clear_is_one_above_the_table_and_zero_through_it() -> None:
    ev = _setup(8)
    kin = ev.robot.kin
    assert float(table_clear(ev, torch.tensor(Q_HOME))) == 1.0  # the TCP 0.4 m up, the arm above
    T = kin.tcp_pose(torch.tensor(Q_HOME)).clone()
    # the TCP 8 cm below the table top: the tool body (which ends 5 cm above the TCP, the fingers
    # carry no spheres) reaches 3 cm into it
    T[2, 3] = -0.08
    qs, valid = ik_all(kin, T)
    assert bool(valid.any())
    assert (table_clear(ev, qs[valid]) == 0.0).all()


def test_prefer_clear_never_chooses_fewer_keyframes_clear_of_the_world() -> None:
    # both choices see the same random first-branch costs; preferring clear branches trades chain
    # length for clear keyframes, so no particle ends up with fewer of them
    ev = _setup()
    P = ev.pb.params
    Q_plain, ok_plain = seed_keyframes(ev, P, torch.Generator().manual_seed(0))
    Q_pref, ok = seed_keyframes(ev, P, torch.Generator().manual_seed(0), prefer_clear=True)
    assert torch.equal(ok, ok_plain)
    n_plain = (world_clear(ev, Q_plain) > 0).sum(-1)[ok]
    n_pref = (world_clear(ev, Q_pref) > 0).sum(-1)[ok]
    assert bool((n_pref >= n_plain).all())
    assert int(n_pref.sum()) > int(n_plain.sum())


def test_world_clear_sees_the_stirrer_the_table_test_does_not() -> None:
    ev = _setup(8, seed=4)  # beaker_A stands in G12, behind the stirrer
    lay = load_layout()
    x, y = lay.grid.centre("G8")
    T = ev.robot.kin.tcp_pose(torch.tensor(Q_HOME)).clone()
    T[:3, 3] = torch.tensor([x, y, 0.09])  # the TCP 3 cm above the stirrer's top: the tool in it
    qs, valid = ik_all(ev.kin, T)
    q = qs[valid]
    assert len(q) and bool((table_clear(ev, q) > 0).any())
    assert bool((world_clear(ev, q) == 0).all())


def test_conditioning_clears_the_pick_of_a_beaker_behind_the_stirrer() -> None:
    # few side grasps keep the tool off the stirrer (alpha within ~15 deg, at the top of the height
    # range); conditioning redraws the pick until the pool holds them, within the samplers' ranges
    ev = _setup(512, seed=4)
    pb, P = ev.pb, ev.pb.params
    pick = pb.blocks[0]
    fns = [fn for _, fn in pb.keyframes[pick.kf_start : pick.kf_end]]
    before = block_clear(ev, P, fns, torch.arange(512))
    new, n = condition_blocks(ev, P, torch.Generator().manual_seed(2))
    after = block_clear(ev, new, fns, torch.arange(512))
    assert n > 0 and int(before.sum()) < 0.02 * 512 and bool(after.all())
    keys = list(P)[pick.params_start : pick.params_end]
    for k in keys:
        assert torch.equal(new[k][before], P[k][before])  # a clear pick keeps its parameters
    h = object_by_id(pb.world, "beaker_A").height_m
    assert bool((new["beaker_A:tz"].abs() <= h / 3 + 1e-6).all())
    assert set(new["fixed:beaker_A:yaw"].tolist()) <= {float(torch.tensor(v)) for v in SIDE_YAWS}


def test_a_block_nothing_can_clear_is_conditioned_on_the_table_alone() -> None:
    ev = _setup()
    P = ev.pb.params
    import services.planner.seeding as seeding

    real = seeding.world_clear
    seeding.world_clear = lambda ev, q: torch.zeros(q.shape[:-1])
    try:
        new, n = condition_blocks(ev, P, torch.Generator().manual_seed(2))
    finally:
        seeding.world_clear = real
    pick = ev.pb.blocks[0]  # its keyframes depend on its own parameters only
    fns = [fn for _, fn in ev.pb.keyframes[pick.kf_start : pick.kf_end]]
    feas = block_clear(ev, P, fns, torch.arange(len(P["beaker_A:tz"])), table_clear)
    keys = list(P)[pick.params_start : pick.params_end]
    old = torch.stack([P[k] for k in keys], -1)
    now = torch.stack([new[k] for k in keys], -1)
    assert n > 0 and 0 < int(feas.sum()) < len(feas)
    assert torch.equal(now[feas], old[feas])  # a table-clear pick keeps its parameters
    donors = {tuple(r.tolist()) for r in old[feas]}
    # every other particle holds, for all of the pick's parameters together, one table-clear
    # particle's values (a block is never mixed from two donors)
    assert all(tuple(r.tolist()) in donors for r in now[~feas])
