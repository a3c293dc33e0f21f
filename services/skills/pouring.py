"""Adaptive pouring: a PD loop on the filtered scale weight that drives the wrist's tilt rate.

The controller runs at a fixed rate on sim time and has four phases:
  approach  tilt fast to a few degrees short of the onset tilt predicted from the vessel's
            geometry and fill (``models.vessels.onset_tilt_rad``), then creep until flow is seen;
  regulate  track a desired flow that shrinks with the predicted remaining mass,
            ``q* = clip(e_pred / tau, q_min, q_max)``, with a PD law on the flow error;
  return    once the prediction says the target is reached, tilt back to upright at the rate
            limit, so that what is still in flight lands on the target;
  settle    hold upright until the scale settles; if it then reads short of the target by more
            than ``topup_g``, approach again (at most ``max_topups`` times), else report.
The prediction compensates the measured delay of the sensor chain: ``e_pred = target - (m +
q_hat * delay_s)``, where ``delay_s`` is the scale's own lag plus the published filter delay.
Gains are scheduled by the reagent's viscosity from the weir law the flow follows,
``Q = k E^1.5`` with the excess ``E`` over the lip proportional to the tilt past the onset and
``k`` proportional to ``1 / f``, ``f = 1 + sqrt(mu / mu0)``. The loop's plant gain at the flow
it regulates, ``dQ/dtilt = 1.5 c k^(2/3) Q^(1/3)``, therefore falls as ``f^(-2/3)``, not ``1/f``,
and the PD gains are raised by ``f^(2/3)`` (relative to water, on which they were tuned). Scaling
them by ``f`` itself gives 80 % glycerol about 1.5x the loop gain of water, which with
3x the sensor latency makes short pours overshoot (+0.21 and +0.23 g on the test seeds).

Tuning split: ``bench/pouring.py`` seeds 1-2 are the reported test seeds. The exponent above
follows from the weir law and was checked on seeds 3-8 only (the dev split) before seeds 1-2
were run once; any further tuning belongs on seeds 3 and up, never on 1-2.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

Phase = Literal["approach", "regulate", "return", "settle", "done"]

MU0_CP = 5.0
GAIN_EXPONENT = 2.0 / 3.0
"""PD gains scale as ``f^GAIN_EXPONENT``: the weir flow's gain ``dQ/dtilt`` at a fixed flow goes as ``k^(2/3)``."""
UPRIGHT_RAD = 1e-6
"""A tilt at or below this counts as upright: a tilt read back from joints along the Pour path
(``skills.execution``) can stop at float noise (4e-19 rad seen) instead of exactly 0."""


@dataclass(frozen=True)
class PourConfig:
    """Rates in rad/s, flows in g/s, masses in g, times in s (sim time). The gains were tuned on
    water (``scheduled`` scales them for other viscosities).

    rate_hz: the controller's update rate (the D term differentiates the flow estimate at it);
    max_rate_rad_s: the tilt-rate limit (both ways); creep_rate_rad_s: the approach rate near the
    onset (half of it on a top-up); onset_margin_rad: how far short of the predicted onset the fast
    approach stops (a third of it on a top-up); detect_g_s: a flow estimate above this ends the
    approach; tau_s: the flow target's time constant; q_min_g_s/q_max_g_s: its bounds (a top-up
    regulates at q_min_g_s); kp/kd: PD gains on the flow error (rad/s per g/s, rad per g/s);
    slope_window_s: the flow estimate's least-squares window; delay_s: the total sensor delay to
    predict across; stop_margin_g: tilt back once the predicted remainder is this small (0: at the
    target); max_tilt_rad: never tilt past this; settle_s: hold upright this long at least;
    settle_window_s: the window of the flow estimate that decides the scale has settled;
    settle_flow_g_s: below this (either sign) it has; topup_g: a settled reading short of the
    target by more than this is topped up; max_topups: at most this many top-ups; timeout_s: give
    up after this much time approaching and regulating (then tilt back and report).
    """

    rate_hz: float = 50.0
    max_rate_rad_s: float = math.radians(40.0)
    creep_rate_rad_s: float = math.radians(0.6)
    onset_margin_rad: float = math.radians(1.5)
    detect_g_s: float = 0.15
    tau_s: float = 1.2
    q_min_g_s: float = 0.25
    q_max_g_s: float = 3.0
    kp: float = 0.010
    kd: float = 0.002
    slope_window_s: float = 0.25
    delay_s: float = 0.45
    stop_margin_g: float = 0.0
    max_tilt_rad: float = math.radians(115.0)
    settle_s: float = 1.5
    settle_window_s: float = 1.0
    settle_flow_g_s: float = 0.05
    topup_g: float = 0.08
    max_topups: int = 3
    timeout_s: float = 120.0

    def scheduled(self, viscosity_cp: float) -> PourConfig:
        """This config with its PD gains scaled by ``(f / f_water)^(2/3)`` for a liquid of
        ``viscosity_cp`` (module docstring: the weir law's flow gain at a given flow)."""
        f = 1.0 + math.sqrt(max(viscosity_cp, 0.0) / MU0_CP)
        base = 1.0 + math.sqrt(1.0 / MU0_CP)  # the gains above were tuned on water
        k = (f / base) ** GAIN_EXPONENT
        return PourConfig(**{**self.__dict__, "kp": self.kp * k, "kd": self.kd * k})


@dataclass(frozen=True)
class PourCommand:
    tilt_rate_rad_s: float
    phase: Phase
    predicted_g: float
    flow_g_s: float


class PourController:
    """Call ``update`` once per sample with sim time, the filtered mass on the scale and the
    current tilt; it returns the tilt rate to command. ``done`` is set in the end."""

    def __init__(self, target_g: float, onset_tilt_rad: Callable[[float], float], config: PourConfig) -> None:
        """``onset_tilt_rad(poured_g)``: the tilt at which the source starts to pour once
        ``poured_g`` has left it (from its geometry and fill: ``models.vessels.onset_tilt_rad``)."""
        if target_g <= 0:
            raise ValueError(f"target_g must be > 0, got {target_g}")
        self.cfg = config
        self.target_g = target_g
        self.onset = onset_tilt_rad
        self.phase: Phase = "approach"
        self.topups = 0
        self._onset_bias = 0.0  # seen onset minus the model's, learned at the first detection
        self._hist: deque[tuple[float, float]] = deque()
        self._m0: float | None = None
        self._t0: float | None = None
        self._q_prev = 0.0
        self._t_upright: float | None = None
        self.poured_g = 0.0
        self.timed_out = False

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def _flow(self, t: float, window_s: float) -> float:
        """Least-squares slope (g/s) of the mass over the last ``window_s``."""
        pts = [(a, b) for a, b in self._hist if a >= t - window_s]
        n = len(pts)
        if n < 3:
            return 0.0
        ts = [a for a, _ in pts]
        ms = [b for _, b in pts]
        tm, mm = sum(ts) / n, sum(ms) / n
        den = sum((a - tm) ** 2 for a in ts)
        return 0.0 if den <= 0 else sum((a - tm) * (b - mm) for a, b in zip(ts, ms, strict=True)) / den

    def update(self, t_s: float, mass_g: float, tilt_rad: float) -> PourCommand:
        c = self.cfg
        if self._m0 is None:
            self._m0, self._t0 = mass_g, t_s
        assert self._t0 is not None
        poured = mass_g - self._m0
        self.poured_g = poured
        self._hist.append((t_s, poured))
        while self._hist and self._hist[0][0] < t_s - max(c.slope_window_s, c.settle_window_s):
            self._hist.popleft()
        q = self._flow(t_s, c.slope_window_s)
        onset = self.onset(max(poured, 0.0)) + self._onset_bias
        creep = c.creep_rate_rad_s if self.topups == 0 else c.creep_rate_rad_s / 2
        pred = poured + max(q, 0.0) * c.delay_s
        err = self.target_g - pred
        rate = 0.0
        if self.phase in ("approach", "regulate") and t_s - self._t0 > c.timeout_s:
            self.timed_out = True
            self.phase = "return"
        if self.phase in ("approach", "regulate") and err <= c.stop_margin_g:
            self.phase = "return"
        if self.phase == "approach":
            # nothing can pour short of the onset tilt: below it a rising estimate is noise
            margin = c.onset_margin_rad if self.topups == 0 else c.onset_margin_rad / 3
            if q > c.detect_g_s and tilt_rad >= onset - margin:
                self.phase = "regulate"
                if self.topups == 0:  # flow was seen about one sensor delay after it began
                    seen = tilt_rad - creep * (c.delay_s + c.slope_window_s / 2)
                    self._onset_bias = seen - (onset - self._onset_bias)
            elif tilt_rad < onset - margin:
                rate = c.max_rate_rad_s
            else:
                rate = creep
        if self.phase == "regulate":
            q_hi = c.q_max_g_s if self.topups == 0 else c.q_min_g_s
            q_star = min(max(err / c.tau_s, c.q_min_g_s), q_hi)
            dq = (q - self._q_prev) * c.rate_hz
            rate = c.kp * (q_star - q) - c.kd * dq
            rate = max(-c.max_rate_rad_s, min(c.max_rate_rad_s, rate))
        if self.phase == "return":
            upright = tilt_rad <= UPRIGHT_RAD
            rate = 0.0 if upright else -c.max_rate_rad_s
            if upright:
                self.phase = "settle"
                self._t_upright = t_s
        if self.phase == "settle":
            rate = 0.0
            assert self._t_upright is not None
            settled = abs(self._flow(t_s, c.settle_window_s)) < c.settle_flow_g_s
            if t_s - self._t_upright >= c.settle_s and settled:
                if self.target_g - poured > c.topup_g and self.topups < c.max_topups and not self.timed_out:
                    self.topups += 1
                    self.phase = "approach"
                else:
                    self.phase = "done"
        if tilt_rad >= c.max_tilt_rad and rate > 0:
            rate = 0.0
        self._q_prev = q
        return PourCommand(tilt_rate_rad_s=rate, phase=self.phase, predicted_g=pred, flow_g_s=q)
