"""Mass-conserving liquid model of the vessels' contents.

Each vessel is modelled as an upright cylinder of the registry's height whose *effective*
interior radius makes its volume up to the rim equal the registry capacity
(``r_eff = sqrt(capacity / (pi h))``), so flasks and bottles with narrow necks behave as
narrower cylinders; the pour lip is the registry's opening radius.

Outflow (``pour_rate_ml_s``): tilting by ``theta`` lowers the volume the vessel can retain,
``V_keep(theta)`` (exact for a cylinder, by quadrature over the base). Liquid above that level
drains over the lip like a broad-crested weir, ``Q = C b sqrt(2 g) dh^1.5 / (1 + (mu/mu0)^0.5)``,
with ``dh`` the excess volume spread over the free surface and ``b`` the lip width; viscosity
slows it (water 1 cP drains ~4x faster than 80 % glycerol at 60 cP).

Transport slosh: a vessel that is held and moving faster than ``CARRY_SPEED_M_S`` while tilted
more than ``SAFE_TILT_DEG`` (the project's 5° upright rule) loses
``SLOSH_RATE_PER_S_RAD * (theta - 5°) * V`` ml/s over the rim, on top of any weir outflow.

Everything that leaves a vessel goes either into the target whose opening lies under the lip,
or into ``spilled``; ``LiquidState.total_mass_g`` therefore never changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

G_M_S2 = 9.81
WEIR_C = 0.6
MU0_CP = 5.0
SAFE_TILT_DEG = 5.0
CARRY_SPEED_M_S = 0.01
SLOSH_RATE_PER_S_RAD = 0.5
_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)


@dataclass(frozen=True)
class Reagent:
    density_g_ml: float
    viscosity_cp: float


REAGENTS: dict[str, Reagent] = {
    "water": Reagent(0.997, 0.89),
    "ethanol": Reagent(0.789, 1.07),
    "glycerol_50": Reagent(1.126, 6.0),
    "glycerol_80": Reagent(1.208, 60.1),
}
"""Density and viscosity at 25 °C (CRC Handbook figures; glycerol mixes are mass fractions)."""


def reagent(name: str) -> Reagent:
    """Look a reagent up. Raises ValueError listing the known ones."""
    try:
        return REAGENTS[name]
    except KeyError:
        raise ValueError(f"unknown reagent {name!r}; reagents: {', '.join(REAGENTS)}") from None


@dataclass
class Contents:
    """What one vessel holds: volume per reagent (ml) and the contents' temperature (°C)."""

    parts_ml: dict[str, float] = field(default_factory=dict)
    temp_c: float = 20.0

    @property
    def volume_ml(self) -> float:
        return sum(self.parts_ml.values())

    @property
    def mass_g(self) -> float:
        return sum(v * reagent(r).density_g_ml for r, v in self.parts_ml.items())

    @property
    def viscosity_cp(self) -> float:
        """Volume-fraction log mixing (Arrhenius rule); 0 when empty."""
        v = self.volume_ml
        if v <= 0:
            return 0.0
        return math.exp(sum(p / v * math.log(reagent(r).viscosity_cp) for r, p in self.parts_ml.items()))

    def take(self, volume_ml: float) -> dict[str, float]:
        """Remove ``volume_ml`` (clipped to what is there) in proportion; returns the removed parts."""
        v = self.volume_ml
        if v <= 0 or volume_ml <= 0:
            return {}
        f = min(volume_ml / v, 1.0)
        out = {r: p * f for r, p in self.parts_ml.items()}
        for r in out:
            self.parts_ml[r] -= out[r]
        return out

    def add(self, parts: dict[str, float], temp_c: float | None = None) -> None:
        """Add parts (ml per reagent); temperature mixes by volume when ``temp_c`` is given."""
        add_v = sum(parts.values())
        if temp_c is not None and add_v > 0:
            v = self.volume_ml
            self.temp_c = (self.temp_c * v + temp_c * add_v) / (v + add_v)
        for r, p in parts.items():
            self.parts_ml[r] = self.parts_ml.get(r, 0.0) + p


@dataclass(frozen=True)
class VesselShape:
    """Interior height (m), effective radius (m) and lip (opening) radius (m) of a vessel."""

    height_m: float
    radius_m: float
    lip_radius_m: float

    @staticmethod
    def from_capacity(capacity_ml: float, height_m: float, opening_radius_m: float) -> VesselShape:
        return VesselShape(height_m, math.sqrt(capacity_ml * 1e-6 / (math.pi * height_m)), opening_radius_m)

    @property
    def capacity_ml(self) -> float:
        return math.pi * self.radius_m**2 * self.height_m * 1e6


def retained_volume_ml(shape: VesselShape, tilt_rad: float) -> float:
    """Largest volume (ml) a cylinder tilted by ``tilt_rad`` holds with its surface at the rim.

    The surface is the plane through the low rim point; the column height above base point x
    (measured from the low wall across the diameter) is ``h - x tan(theta)``, integrated over the
    base chords ``2 sqrt(r^2 - (x - r)^2)``. At 0 this is the capacity; at >= 90° it is 0.
    """
    if tilt_rad <= 0:
        return shape.capacity_ml
    if tilt_rad >= math.pi / 2:
        return 0.0
    r, h, t = shape.radius_m, shape.height_m, math.tan(tilt_rad)
    if h >= 2 * r * t:
        # The surface still covers the whole base: the column's mean height is h - r tan(theta).
        return math.pi * r * r * (h - r * t) * 1e6
    return retained_by_quadrature(shape, tilt_rad)


def retained_by_quadrature(shape: VesselShape, tilt_rad: float) -> float:
    """``retained_volume_ml`` by Gauss-Legendre quadrature of the column height over the base;
    valid for every tilt in (0, 90°), used where the surface exposes part of the base."""
    r, h, t = shape.radius_m, shape.height_m, math.tan(tilt_rad)
    x_end = min(h / t, 2 * r)
    # Substituting x = r (1 - cos(phi)) removes the chord's square-root end singularity, so the
    # Gauss-Legendre rule is exact to rounding for this smooth integrand.
    phi_end = math.acos(max(-1.0, 1.0 - x_end / r))
    phi = (_GL_X + 1) * phi_end / 2
    x = r * (1 - np.cos(phi))
    integrand = (h - x * t) * 2 * r * r * np.sin(phi) ** 2
    return float(np.sum(_GL_W * integrand) * phi_end / 2 * 1e6)


def pour_rate_ml_s(shape: VesselShape, contents: Contents, tilt_rad: float) -> float:
    """Weir outflow (ml/s) over the lip for the current tilt, fill and viscosity (module docstring)."""
    excess_ml = contents.volume_ml - retained_volume_ml(shape, tilt_rad)
    if excess_ml <= 0:
        return 0.0
    surface_m2 = math.pi * shape.radius_m**2 / max(math.cos(tilt_rad), 0.05)
    dh = excess_ml * 1e-6 / surface_m2
    lip_w = 2 * shape.lip_radius_m
    q = WEIR_C * lip_w * math.sqrt(2 * G_M_S2) * dh**1.5 * 1e6
    return q / (1 + math.sqrt(contents.viscosity_cp / MU0_CP))


def slosh_rate_ml_s(contents: Contents, tilt_rad: float, carried: bool) -> float:
    """Spill rate (ml/s) of a carried vessel tilted past the 5° rule; 0 when upright or at rest."""
    over = tilt_rad - math.radians(SAFE_TILT_DEG)
    if not carried or over <= 0:
        return 0.0
    return SLOSH_RATE_PER_S_RAD * over * contents.volume_ml


@dataclass(frozen=True)
class VesselFrame:
    """A vessel's pose facts for one step: tilt (rad), lip point (base frame, m), whether carried."""

    tilt_rad: float
    lip_m: tuple[float, float, float]
    top_m: tuple[float, float, float]
    carried: bool


@dataclass
class LiquidState:
    """Contents of every vessel plus everything spilled (ml per reagent)."""

    contents: dict[str, Contents]
    shapes: dict[str, VesselShape]
    spilled_ml: dict[str, float] = field(default_factory=dict)
    spilled_by: dict[str, float] = field(default_factory=dict)
    poured_into: dict[str, float] = field(default_factory=dict)

    @property
    def total_mass_g(self) -> float:
        spilled = sum(v * reagent(r).density_g_ml for r, v in self.spilled_ml.items())
        return sum(c.mass_g for c in self.contents.values()) + spilled

    def receiver(self, source: str, lip: tuple[float, float, float], frames: dict[str, VesselFrame]) -> str | None:
        """The vessel whose opening lies under ``lip`` (within its opening radius, below the lip)."""
        for name, f in frames.items():
            if name == source:
                continue
            dx, dy = lip[0] - f.top_m[0], lip[1] - f.top_m[1]
            if (
                f.tilt_rad < math.radians(30)
                and lip[2] > f.top_m[2]
                and math.hypot(dx, dy) <= self.shapes[name].lip_radius_m
            ):
                return name
        return None

    def step(self, dt_s: float, frames: dict[str, VesselFrame]) -> dict[str, float]:
        """Advance by ``dt_s``; returns the ml that left each vessel that lost liquid."""
        out: dict[str, float] = {}
        for name, f in frames.items():
            c = self.contents[name]
            if c.volume_ml <= 0:
                continue
            shape = self.shapes[name]
            weir = pour_rate_ml_s(shape, c, f.tilt_rad) * dt_s
            # The weir never drains below the retained level within a step; slosh takes the rest.
            weir = min(weir, max(c.volume_ml - retained_volume_ml(shape, f.tilt_rad), 0.0))
            slosh = min(slosh_rate_ml_s(c, f.tilt_rad, f.carried) * dt_s, c.volume_ml - weir)
            if weir + slosh <= 0:
                continue
            temp = c.temp_c
            target = self.receiver(name, f.lip_m, frames) if weir > 0 else None
            if weir > 0:
                parts = c.take(weir)
                if target is not None:
                    self.contents[target].add(parts, temp)
                    self.poured_into[target] = self.poured_into.get(target, 0.0) + weir
                else:
                    self._spill(name, parts)
            if slosh > 0:
                self._spill(name, c.take(slosh))
            out[name] = weir + slosh
        return out

    def _spill(self, source: str, parts: dict[str, float]) -> None:
        for r, p in parts.items():
            self.spilled_ml[r] = self.spilled_ml.get(r, 0.0) + p
        self.spilled_by[source] = self.spilled_by.get(source, 0.0) + sum(parts.values())
