"""``OptimizerCfg``: the settings of the batched particle optimiser (``optimizer.py``) and of the costs
its ``Evaluator`` (``evaluator.py``) weighs."""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas.planner import CARRY_TILT_LIMIT_DEG


@dataclass(frozen=True)
class OptimizerCfg:
    """One attempt of ``optimizer.optimise``. Steps are Adam steps; rates are Adam learning rates in
    the units of what they move (rad for joints and angles, m for metric parameters)."""

    # B, the particles optimised together in one attempt; bench/planner.py runs at this default
    particles: int = 256
    # the most Adam steps of one attempt; the planner then retries with fresh particles
    max_steps: int = 200
    # steps between IK projections and satisfaction checks (and one before the first step): an
    # attempt can end only at a check, so a small value ends it soon after a particle satisfies
    check_every: int = 5
    # on the keyframe and via joint configurations Q, V, rad
    lr_q: float = 0.02
    # on the skeleton's angular parameters (every one not metric: grasp angles, yaws, pour directions),
    # rad: larger than lr_q because a side grasp's approach angle must often turn by a radian to clear
    # a neighbour
    lr_angle: float = 0.1
    # on the metric parameters (names ending in one of ``optimizer.METRIC_PARAMS``: the grasp height
    # tz and the placement positions x, y, dx, dy), m
    lr_metric: float = 0.005
    # points per piece of every motion where the costs are evaluated while optimising (a third of
    # them, at least one, on a short motion without a via); their offset along the path is drawn
    # anew each step, so over the steps the costs see the whole path
    samples_per_piece: int = 3
    # points per piece of the dense re-check of satisfying particles (the same density as the
    # sequential baseline's ``SequentialCfg.dense_samples``)
    dense_samples: int = 40
    # the most satisfying particles (lowest cost first) dense-checked, and offered to the final
    # check, at one check
    max_candidates: int = 8
    # an attempt ends once the least summed violation over the particles (zero while some
    # particle satisfies every constraint) has not fallen by 10 % for this many steps: so also
    # when every candidate keeps failing the dense or final check. The planner then retries
    # with fresh particles
    stall_steps: int = 40
    # the pool holds oversample * particles draws; when none of its first ``particles`` draws
    # satisfies every constraint as drawn, the lowest-cost ``particles`` of the whole pool start
    oversample: int = 4
    # deg: the carried vessel's largest tilt from upright (the upright constraint); ``plan`` sets
    # it from the request, whose default is the paper's bound
    max_tilt_deg: float = CARRY_TILT_LIMIT_DEG
    # where every tensor of the search lives: "cpu" (the default, what the tests run) or "cuda"
    device: str = "cpu"
    # the weight of each cost term (keys: the registry of ``costs.make_cost``). The keyframe pose
    # and the constraints weigh 1e3, upright 1e4 (its violation is in units of 1 - cos(tilt), about
    # 0.004 at 5 deg) and joint_limits 1e2; path_length and joint_margin are preferences, weighed
    # far below them
    weights: dict[str, float] = field(
        default_factory=lambda: {
            "pose": 1e3,
            "joint_limits": 1e2,
            "self_collision": 1e3,
            "robot_world": 1e3,
            "held_world": 1e3,
            "upright": 1e4,
            "region": 1e3,
            "stability": 1e3,
            "path_length": 1e-3,
            "joint_margin": 1e-2,
        }
    )
