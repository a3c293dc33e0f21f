"""The hotplate-stirrer: first-order plate and contents temperatures, stirrer spin-up.

Plate: ``dT/dt = (T_set - T) / tau_plate``, with the heating rate capped at ``max_ramp_c_s``
(a real element has finite power); setpoint ``None`` means off (the plate cools toward ambient).
Contents of a vessel standing on the plate follow the plate with ``tau_contents_s``; off the
plate they relax to ambient with ``tau_ambient_s``. Stirrer: ``d rpm/dt = (rpm_set - rpm) / tau_spin``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HotplateConfig:
    """The model of the module docstring: temperatures in °C, time constants in s."""

    # °C: the room, where the plate starts and what it and the contents cool toward; setpoints
    # down to 30 °C below it are accepted (a chilling plate)
    ambient_c: float = 20.0
    # s: the plate's time constant toward its setpoint
    tau_plate_s: float = 20.0
    # °C/s: the fastest the plate heats (a real element has finite power); cooling is not capped
    max_ramp_c_s: float = 2.0
    # s: the time constant of a vessel's contents toward the plate while the vessel stands on it
    tau_contents_s: float = 15.0
    # s: the same toward ambient off the plate: far slower, so contents carried away keep their heat
    tau_ambient_s: float = 600.0
    # s: the stirrer's time constant toward its target speed
    tau_spin_s: float = 1.5
    # °C: the highest setpoint accepted (set_temperature raises above it)
    max_temp_c: float = 340.0
    # rpm: the highest stirrer speed accepted (set_rpm raises above it)
    max_rpm: float = 1500.0
    # °C: the std of the white noise on the thermocouple reading (0: a noiseless reading)
    noise_c: float = 0.05


class HotplateModel:
    def __init__(self, config: HotplateConfig, rng: np.random.Generator) -> None:
        self.config, self._rng = config, rng
        self.plate_c = config.ambient_c
        self.setpoint_c: float | None = None
        self.rpm = 0.0
        self.rpm_setpoint = 0.0

    def set_temperature(self, setpoint_c: float | None) -> None:
        """Heat toward ``setpoint_c`` (°C), or switch the heater off with None. Raises ValueError out of range."""
        if setpoint_c is not None and not self.config.ambient_c - 30 <= setpoint_c <= self.config.max_temp_c:
            raise ValueError(f"setpoint_c {setpoint_c} outside [{self.config.ambient_c - 30}, {self.config.max_temp_c}]")
        self.setpoint_c = setpoint_c

    def set_rpm(self, rpm: float) -> None:
        """Stirrer target speed (rpm, 0 = off). Raises ValueError outside [0, max_rpm]."""
        if not 0 <= rpm <= self.config.max_rpm:
            raise ValueError(f"rpm {rpm} outside [0, {self.config.max_rpm}]")
        self.rpm_setpoint = rpm

    def step(self, dt_s: float) -> None:
        c = self.config
        target = c.ambient_c if self.setpoint_c is None else self.setpoint_c
        rate = (target - self.plate_c) / c.tau_plate_s
        rate = min(rate, c.max_ramp_c_s)
        self.plate_c += rate * dt_s
        self.rpm += (self.rpm_setpoint - self.rpm) * (1 - math.exp(-dt_s / c.tau_spin_s))

    def contents_step(self, temp_c: float, on_plate: bool, dt_s: float) -> float:
        """The contents' temperature after ``dt_s`` (°C)."""
        c = self.config
        target, tau = (self.plate_c, c.tau_contents_s) if on_plate else (c.ambient_c, c.tau_ambient_s)
        return target + (temp_c - target) * math.exp(-dt_s / tau)

    def thermocouple_c(self) -> float:
        """Raw plate reading (°C) with noise."""
        return self.plate_c + (self._rng.normal(0.0, self.config.noise_c) if self.config.noise_c > 0 else 0.0)
