"""Scale and temperature stream filters (paper, Section III-C3).

Each raw sample passes a running median over ``median_window`` samples (it removes isolated
spikes, such as a thermocouple's electrical glitches or a bump on the scale, without smearing
them) and then a first-order low-pass ``y += a (m - y)`` with ``a = 1 - exp(-dt / tau_s)``
(it averages the remaining Gaussian noise). Samples arrive at a fixed rate ``rate_hz`` on sim time.

Delay: on a slowly changing input (a pour's rising weight) the output lags by a constant
group delay, which the pouring controller adds to its prediction horizon:

    delay_s = ((median_window - 1) / 2 + (1 - a) / a) / rate_hz

(a running median of a ramp returns the middle sample; a first-order filter's steady-state lag
on a ramp is (1 - a) / a samples). ``measure_ramp_delay_s`` measures it by running a ramp
through a fresh filter; the tests check that the two agree.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FilterConfig:
    """No defaults: each stream has its own (``SCALE_FILTER``, ``TEMPERATURE_FILTER``, which say why).
    rate_hz: sample rate, Hz; median_window: the median filter's length in samples, odd, >= 1;
    tau_s: low-pass time constant, s (> 0); settle_band: the settled flag needs the output's range
    over the last settle_time_s to stay within this band (units of the signal); settle_time_s: that
    window, s."""

    rate_hz: float
    median_window: int
    tau_s: float
    settle_band: float
    settle_time_s: float

    def __post_init__(self) -> None:
        if self.rate_hz <= 0 or self.tau_s <= 0 or self.settle_time_s <= 0 or self.settle_band <= 0:
            raise ValueError(f"rate_hz, tau_s, settle_band and settle_time_s must be > 0: {self}")
        if self.median_window < 1 or self.median_window % 2 == 0:
            raise ValueError(f"median_window must be odd and >= 1, got {self.median_window}")

    @property
    def alpha(self) -> float:
        """The low-pass gain per sample, 1 - exp(-dt / tau)."""
        return 1.0 - math.exp(-1.0 / (self.rate_hz * self.tau_s))

    def predicted_delay_s(self) -> float:
        """Group delay in s of median + low-pass on a ramp (module docstring)."""
        a = self.alpha
        return ((self.median_window - 1) / 2 + (1 - a) / a) / self.rate_hz


SCALE_FILTER = FilterConfig(rate_hz=50.0, median_window=5, tau_s=0.05, settle_band=0.05, settle_time_s=0.3)
"""Scale (g): 50 Hz, 5-sample median, 50 ms low-pass; settled = within 0.05 g over 0.3 s.
Group delay 0.081 s: short next to a pour's seconds, and the 0.05 g band is a quarter of the
0.2 g pouring tolerance."""

TEMPERATURE_FILTER = FilterConfig(
    rate_hz=10.0, median_window=5, tau_s=1.0, settle_band=0.5, settle_time_s=5.0
)
"""Hotplate temperature (deg C): 10 Hz, 5-sample median, 1 s low-pass (a hotplate changes over
tens of seconds); settled = within 0.5 deg C over 5 s. Group delay 1.15 s."""


class StreamFilter:
    """Median + first-order low-pass over a fixed-rate stream, with a settled flag."""

    def __init__(self, config: FilterConfig) -> None:
        self.config = config
        self._window: deque[float] = deque(maxlen=config.median_window)
        self._y: float | None = None
        self._recent: deque[float] = deque(maxlen=max(1, round(config.settle_time_s * config.rate_hz)))

    def reset(self) -> None:
        self._window.clear()
        self._recent.clear()
        self._y = None

    def update(self, raw: float) -> float:
        """Feed one raw sample; returns the filtered value. The first sample initialises the
        low-pass (no ramp up from 0); until the window fills, the median is over what there is."""
        self._window.append(float(raw))
        m = float(np.median(self._window))
        self._y = m if self._y is None else self._y + self.config.alpha * (m - self._y)
        self._recent.append(self._y)
        return self._y

    @property
    def value(self) -> float | None:
        return self._y

    @property
    def settled(self) -> bool:
        """True once a full settle window of outputs stays within ``settle_band``."""
        r = self._recent
        return len(r) == r.maxlen and (max(r) - min(r)) <= self.config.settle_band

    def delay_s(self) -> float:
        """The group delay to publish with each sample (the predicted value, which
        ``measure_ramp_delay_s`` confirms)."""
        return self.config.predicted_delay_s()


def measure_ramp_delay_s(config: FilterConfig, duration_s: float = 20.0, slope: float = 1.0) -> float:
    """Measured group delay in s: run a ramp ``slope * t`` through a fresh filter and return
    the lag (input minus output, divided by the slope) averaged over the last quarter, when
    the start-up transient has died out."""
    f = StreamFilter(config)
    n = int(duration_s * config.rate_hz)
    t = np.arange(n) / config.rate_hz
    y = np.array([f.update(slope * ti) for ti in t])
    tail = slice(3 * n // 4, n)
    return float(np.mean((slope * t[tail] - y[tail]) / slope))
