"""A pouring plant for the controller: the sim's own liquid and scale models, without the arm.

The source vessel's tilt integrates the commanded tilt rate through a first-order actuator lag
(the wrist's position loop); what leaves the lip (``services.sim.liquid.pour_rate_ml_s``, the
same weir law the MuJoCo lab uses) falls for ``fall_s`` and lands in the target on the scale;
the scale (``services.sim.scale.ScaleModel``: settling, latency, moving average, noise, 0.01 g
steps) is read at 50 Hz through perception's filter (``services.perception.filters``). The whole
MuJoCo lab is exercised by the end-to-end test; this isolates the controller so that its error
distribution can be measured over many targets, liquids and sensor settings.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from models import load_labware, load_reagents
from models.vessels import interior_radius_m, onset_tilt_rad
from services.perception.filters import SCALE_FILTER, StreamFilter
from services.sim.liquid import Contents, VesselShape, pour_rate_ml_s
from services.sim.scale import ScaleConfig, ScaleModel
from services.skills.pouring import PourConfig, PourController

DT_S = 0.002


@dataclass(frozen=True)
class PourTrial:
    target_g: float
    poured_g: float
    error_g: float
    overshoot_g: float
    spill_g: float
    duration_s: float
    max_tilt_deg: float
    timed_out: bool
    phases: tuple[str, ...] = ()
    max_rate_rad_s: float = 0.0


def lip_offset_m(radius_m: float, height_m: float, tilt_rad: float) -> float:
    """Horizontal position (m) of the pour lip relative to the grasp axis through the vessel's
    centre, for a vessel tilted by ``tilt_rad`` about that axis."""
    return radius_m * math.cos(tilt_rad) + height_m / 2 * math.sin(tilt_rad)


class PourPlant:
    """The plant alone, stepped by the caller: a source vessel on the wrist, a target on the scale.

    ``step(dt_s, rate_rad_s)`` advances by ``dt_s`` with the commanded tilt rate; ``reading()``
    is the scale's displayed value, ``filtered()`` the last filter output at 50 Hz.
    """

    def __init__(self, reagent: str, *, seed: int, noise_g: float = 0.004, latency_s: float = 0.05,
                 source: str = "beaker", target: str = "flask", fill_ml: float = 60.0, fall_s: float = 0.12,
                 actuator_tau_s: float = 0.04) -> None:
        self.rg = load_reagents().get(reagent)
        kind = load_labware().kinds[source]
        self.r, self.h = interior_radius_m(kind), kind.height_m
        self.shape = VesselShape(self.h, self.r, kind.opening_radius_m)
        self.fill_ml = fill_ml
        self.contents = Contents(parts_ml={reagent: fill_ml})
        self.opening_m = load_labware().kinds[target].opening_radius_m
        self.aim_m = lip_offset_m(self.r, self.h, onset_tilt_rad(self.r, self.h, fill_ml) + math.radians(10))
        self.scale = ScaleModel(ScaleConfig(noise_g=noise_g, latency_s=latency_s), np.random.default_rng(seed))
        self.filter = StreamFilter(SCALE_FILTER)
        self.fall_s, self.tau_s = fall_s, actuator_tau_s
        self.tare_g = 95.0  # the target vessel's own mass
        self.landed_g = self.spill_g = self.peak_g = 0.0
        self.tilt = self.max_tilt = 0.0
        self.t = 0.0
        self._falling: deque[tuple[float, float]] = deque()
        self._next_filter = 0.0
        self._filtered = self.filter.update(self.tare_g)

    def onset(self, poured_g: float) -> float:
        return onset_tilt_rad(self.r, self.h, self.fill_ml - poured_g / self.rg.density_g_ml)

    def step(self, dt_s: float, rate_rad_s: float) -> None:
        end = self.t + dt_s
        while self.t < end - 1e-12:
            reading = self.scale.sample(self.t, DT_S, self.tare_g + self.landed_g)
            if self.t >= self._next_filter:
                self._filtered = self.filter.update(reading)
                self._next_filter += 1.0 / SCALE_FILTER.rate_hz
            # wrist: first-order tracking of the commanded rate
            self.tilt = max(0.0, self.tilt + rate_rad_s * DT_S * (1 - math.exp(-DT_S / self.tau_s)) / (DT_S / self.tau_s))
            self.max_tilt = max(self.max_tilt, self.tilt)
            q_ml = pour_rate_ml_s(self.shape, self.contents, self.tilt) * DT_S
            if q_ml > 0:
                self.contents.take(q_ml)
                if abs(lip_offset_m(self.r, self.h, self.tilt) - self.aim_m) <= self.opening_m:
                    self._falling.append((self.t + self.fall_s, q_ml * self.rg.density_g_ml))
                else:
                    self.spill_g += q_ml * self.rg.density_g_ml
            while self._falling and self._falling[0][0] <= self.t:
                self.landed_g += self._falling.popleft()[1]
            self.peak_g = max(self.peak_g, self.landed_g)
            self.t += DT_S

    def filtered(self) -> float:
        return self._filtered

    def land_all(self) -> None:
        while self._falling:
            self.landed_g += self._falling.popleft()[1]


def run_pour(target_ml: float, reagent: str, *, seed: int, noise_g: float = 0.004, latency_s: float = 0.05,
             source: str = "beaker", target: str = "flask", fill_ml: float = 60.0, fall_s: float = 0.12,
             actuator_tau_s: float = 0.04, config: PourConfig | None = None) -> PourTrial:
    """One closed-loop pour of ``target_ml`` of ``reagent``; figures from the plant's true masses.

    The Pour pose puts the lip over the target's opening at the predicted onset tilt plus 10°
    (as the planner does); liquid that leaves the lip while it is farther than the target's
    opening radius from that point is spilled.
    """
    plant = PourPlant(reagent, seed=seed, noise_g=noise_g, latency_s=latency_s, source=source, target=target,
                      fill_ml=fill_ml, fall_s=fall_s, actuator_tau_s=actuator_tau_s)
    cfg = (config or PourConfig()).scheduled(plant.rg.viscosity_cp)
    cfg = PourConfig(**{**cfg.__dict__, "delay_s": cfg.delay_s + (latency_s - 0.05)})
    target_g = target_ml * plant.rg.density_g_ml
    ctl = PourController(target_g, plant.onset, cfg)
    phases: list[str] = []
    max_rate = 0.0
    dt = 1.0 / cfg.rate_hz
    while not ctl.done and plant.t < cfg.timeout_s + 30:
        out = ctl.update(plant.t, plant.filtered(), plant.tilt)
        max_rate = max(max_rate, abs(out.tilt_rate_rad_s))
        if not phases or phases[-1] != out.phase:
            phases.append(out.phase)
        plant.step(dt, out.tilt_rate_rad_s)
    plant.land_all()
    return PourTrial(target_g=target_g, poured_g=plant.landed_g, error_g=plant.landed_g - target_g,
                     overshoot_g=max(plant.peak_g, plant.landed_g) - target_g, spill_g=plant.spill_g,
                     duration_s=plant.t, max_tilt_deg=math.degrees(plant.max_tilt), timed_out=ctl.timed_out,
                     phases=tuple(phases), max_rate_rad_s=max_rate)
