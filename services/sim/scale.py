"""The electronic scale's signal chain: physics force -> settling -> latency -> noise -> 0.01 g steps.

The true load comes from the MuJoCo force sensor under the plate (the Lab converts newtons to
grams and subtracts the plate's tare). ``ScaleModel.sample`` is fed once per device tick.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScaleConfig:
    """noise_g: std of white noise (g); resolution_g: display step (g); latency_s: transport delay (s);
    settle_tau_s: time constant of the first-order settling (load cell and mechanics; s);
    average_s: window of the balance's moving-average digital filter (s) (it also averages out the
    contact solver's ~0.3 g ripple in the physics force)."""

    noise_g: float = 0.004
    resolution_g: float = 0.01
    latency_s: float = 0.05
    settle_tau_s: float = 0.1
    average_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("noise_g", "latency_s", "settle_tau_s", "average_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"ScaleConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.resolution_g <= 0:
            raise ValueError(f"ScaleConfig.resolution_g must be > 0, got {self.resolution_g}")


class ScaleModel:
    """Stateful sensor model; deterministic for a given ``rng``."""

    def __init__(self, config: ScaleConfig, rng: np.random.Generator) -> None:
        self.config, self._rng = config, rng
        self._filtered: float | None = None
        self._queue: collections.deque[tuple[float, float]] = collections.deque()
        self._window: collections.deque[tuple[float, float]] = collections.deque()
        self.reading_g = 0.0
        self.stable = False

    def sample(self, t_s: float, dt_s: float, true_g: float) -> float:
        """Feed the true load at sim time ``t_s``; returns the displayed reading (g)."""
        c = self.config
        if self._filtered is None:
            self._filtered = true_g
        a = 1.0 if c.settle_tau_s == 0 else 1.0 - math.exp(-dt_s / c.settle_tau_s)
        self._filtered += a * (true_g - self._filtered)
        self._queue.append((t_s, self._filtered))
        delayed = self._queue[0][1]
        while self._queue and self._queue[0][0] <= t_s - c.latency_s:
            delayed = self._queue.popleft()[1]
        self._window.append((t_s, delayed))
        while self._window[0][0] <= t_s - c.average_s:
            self._window.popleft()
        averaged = sum(v for _, v in self._window) / len(self._window)
        noisy = averaged + (self._rng.normal(0.0, c.noise_g) if c.noise_g > 0 else 0.0)
        self.stable = (
            abs(true_g - averaged) < 0.5 and max(v for _, v in self._window) - min(v for _, v in self._window) < 1.0
        )
        self.reading_g = round(noisy / c.resolution_g) * c.resolution_g
        return self.reading_g
