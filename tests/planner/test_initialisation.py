"""The constrained initialisation: the table test, table-aware branch seeding, block recombination."""

from __future__ import annotations

import torch

from services.planner.ik import ik_all
from services.planner.optimizer import Evaluator, OptimizerCfg
from services.planner.robot import RobotModel
from services.planner.scenes import Q_HOME, random_scene
from services.planner.seeding import recombine_blocks, seed_keyframes, table_clear
from services.planner.skeletons import build_problem
from services.planner.world import build_world, scene_from_request

torch.set_num_threads(1)


def _setup(B: int = 512) -> Evaluator:
    world, goal, tool = random_scene("transfer", 15)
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


def test_prefer_clear_picks_a_table_clear_first_branch_wherever_one_exists() -> None:
    ev = _setup()
    P = ev.pb.params
    qs, valid = ik_all(ev.kin, ev.targets(P)[:, 0])  # (B, 8, 6)
    clear_any = ((table_clear(ev, qs) > 0) & valid).any(-1)
    Q_plain, _ = seed_keyframes(ev, P, torch.Generator().manual_seed(0))
    Q_pref, ok = seed_keyframes(ev, P, torch.Generator().manual_seed(0), prefer_clear=True)
    first = table_clear(ev, Q_pref[:, 0]) > 0
    assert bool(first[clear_any & ok].all())
    assert int(first.sum()) > int((table_clear(ev, Q_plain[:, 0]) > 0).sum())


def test_recombination_copies_whole_blocks_from_feasible_particles() -> None:
    ev = _setup()
    P = ev.pb.params
    Q, ok = seed_keyframes(ev, P, torch.Generator().manual_seed(1), prefer_clear=True)
    clear = (table_clear(ev, Q) > 0) & ok[:, None]
    new, n = recombine_blocks(ev, P, Q, ok, torch.Generator().manual_seed(2))
    names = list(P)
    assert n > 0
    for blk in ev.pb.blocks:
        keys = names[blk.params_start : blk.params_end]
        feas = clear[:, blk.kf_start : blk.kf_end].all(-1)
        old = torch.stack([P[k] for k in keys], -1)
        now = torch.stack([new[k] for k in keys], -1)
        assert torch.equal(now[feas], old[feas])  # a clear block keeps its parameters
        donors = {tuple(r.tolist()) for r in old[feas]}
        # every other particle now holds, for all of this block's parameters together, one
        # feasible particle's values (a block is never mixed from two donors)
        assert all(tuple(r.tolist()) in donors for r in now[~feas])
        assert int((~feas).sum()) > 0
