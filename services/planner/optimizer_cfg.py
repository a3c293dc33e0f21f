"""``OptimizerCfg``: the settings of the batched particle optimiser (``optimizer.py``) and of the costs
its ``Evaluator`` (``evaluator.py``) weighs."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class OptimizerCfg:
    particles: int = 256
    max_steps: int = 200
    # measured on Transfer seeds 0-29 (one run each, shared cores): checking every 5 steps
    # instead of 10 and a larger step on the angles (a side grasp's approach angle must often
    # turn by a radian to clear a neighbour) cut the summed steps 300 -> 190; with the
    # table-aware constrained initialisation below, lr_angle 0.1 needed 45 steps in all, 0.05 70
    check_every: int = 5
    lr_q: float = 0.02
    lr_angle: float = 0.1
    lr_metric: float = 0.005
    samples_per_piece: int = 3
    dense_samples: int = 40
    max_candidates: int = 8
    # an attempt ends once the smallest summed violation over the particles has not fallen by 10 %
    # for this many steps (or a candidate kept failing the dense and final checks): the planner
    # then retries with fresh particles. Measured: the failing attempts of the 10-seed runs had
    # all plateaued by step 30-50 of their 200
    stall_steps: int = 40
    # the pool is oversample * particles draws; the B lowest-cost of them start the search
    oversample: int = 4
    max_tilt_deg: float = 5.0
    # where every tensor of the search lives: "cpu" (the default, what the tests run) or "cuda"
    device: str = "cpu"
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
