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


def run_pour(target_ml: float, reagent: str, *, seed: int, noise_g: float = 0.004, latency_s: float = 0.05,
             source: str = "beaker", target: str = "flask", fill_ml: float = 60.0, fall_s: float = 0.12,
             actuator_tau_s: float = 0.04, config: PourConfig | None = None) -> PourTrial:
    """One closed-loop pour of ``target_ml`` of ``reagent``; figures from the plant's true masses.

    The Pour pose puts the lip over the target's opening at the predicted onset tilt plus 10°
    (as the planner does); liquid that leaves the lip while it is farther than the target's
    opening radius from that point is spilled.
    """
    rg = load_reagents().get(reagent)
    kind = load_labware().kinds[source]
    r, h = interior_radius_m(kind), kind.height_m
    shape = VesselShape(h, r, kind.opening_radius_m)
    contents = Contents(parts_ml={reagent: fill_ml})
    opening_m = load_labware().kinds[target].opening_radius_m
    aim_m = lip_offset_m(r, h, onset_tilt_rad(r, h, fill_ml) + math.radians(10))
    spill_g = 0.0
    rng = np.random.default_rng(seed)
    scale = ScaleModel(ScaleConfig(noise_g=noise_g, latency_s=latency_s), rng)
    filt = StreamFilter(SCALE_FILTER)
    cfg = (config or PourConfig()).scheduled(rg.viscosity_cp)
    cfg = PourConfig(**{**cfg.__dict__, "delay_s": cfg.delay_s + (latency_s - 0.05)})
    target_g = target_ml * rg.density_g_ml
    ctl = PourController(target_g, lambda poured_g: onset_tilt_rad(r, h, fill_ml - poured_g / rg.density_g_ml), cfg)
    tare_g = 95.0  # the target vessel's own mass
    landed_g = 0.0
    falling: deque[tuple[float, float]] = deque()
    tilt = cmd = 0.0
    max_tilt = peak = 0.0
    t = 0.0
    control_every = round(1.0 / (cfg.rate_hz * DT_S))
    k = 0
    phases: list[str] = []
    max_rate = 0.0
    while not ctl.done and t < cfg.timeout_s + 30:
        reading = scale.sample(t, DT_S, tare_g + landed_g)
        if k % control_every == 0:
            m = filt.update(reading)
            out = ctl.update(t, m, tilt)
            cmd = out.tilt_rate_rad_s
            max_rate = max(max_rate, abs(cmd))
            if not phases or phases[-1] != out.phase:
                phases.append(out.phase)
        # wrist: first-order tracking of the commanded rate
        tilt = max(0.0, tilt + cmd * DT_S * (1 - math.exp(-DT_S / actuator_tau_s)) / (DT_S / actuator_tau_s))
        max_tilt = max(max_tilt, tilt)
        q_ml = pour_rate_ml_s(shape, contents, tilt) * DT_S
        if q_ml > 0:
            contents.take(q_ml)
            if abs(lip_offset_m(r, h, tilt) - aim_m) <= opening_m:
                falling.append((t + fall_s, q_ml * rg.density_g_ml))
            else:
                spill_g += q_ml * rg.density_g_ml
        while falling and falling[0][0] <= t:
            landed_g += falling.popleft()[1]
        peak = max(peak, landed_g)
        t += DT_S
        k += 1
    while falling:
        landed_g += falling.popleft()[1]
    return PourTrial(target_g=target_g, poured_g=landed_g, error_g=landed_g - target_g,
                     overshoot_g=max(peak, landed_g) - target_g, spill_g=spill_g, duration_s=t,
                     max_tilt_deg=math.degrees(max_tilt), timed_out=ctl.timed_out, phases=tuple(phases),
                     max_rate_rad_s=max_rate)
