"""Mass-conserving liquid model of the vessels' contents.

Geometry and reagent data are shared with the pouring skill, so both see the same lab:
``models.vessels`` (effective interior radius, exact tilted-cylinder retained volume) and
``models/reagents.json`` (``models.load_reagents()``: densities and viscosities).

Each vessel is modelled as an upright cylinder of the registry's height whose *effective*
interior radius makes its volume up to the rim equal the registry capacity
(``models.vessels.interior_radius_m``), so flasks and bottles with narrow necks behave as
narrower cylinders; the pour lip is the registry's opening radius.

Outflow (``pour_rate_ml_s``): tilting by ``theta`` lowers the volume the vessel can retain,
``V_keep(theta)`` (``models.vessels.retained_volume_ml``). Liquid above that level drains over
the lip like a broad-crested weir, ``Q = C b sqrt(2 g) dh^1.5 / (1 + (mu/mu0)^0.5)``, with ``dh``
the excess volume spread over the free surface and ``b`` the lip width; viscosity slows it
(water 1 cP drains ~4x faster than 80 % glycerol at 60 cP).

Transport slosh: a vessel that is held and carried (its centre and its lip both moving faster than
``CARRY_SPEED_M_S``; a pour turns it about its lip, the wrist about its middle) while tilted more
than ``SAFE_TILT_DEG`` (the project's 5° upright rule) loses
``SLOSH_RATE_PER_S_RAD * (theta - 5°) * V`` ml/s over the rim, on top of any weir outflow.

Everything that leaves a vessel goes either into the target whose opening lies under the lip,
or into ``spilled``. The lab's two liquid devices cross the boundary on the books: the dosing
pump's supply (``dispensed_ml``) and the drain (``drained_ml``), so ``LiquidState.balance_g``
(in vessels + spilled + drained - dispensed) never changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from models import LabwareKind, Reagent, load_reagents
from models import vessels as vessel_geometry

G_M_S2 = 9.81
WEIR_C = 0.6
MU0_CP = 5.0
SAFE_TILT_DEG = 5.0
CARRY_SPEED_M_S = 0.03  # of both centre and lip: a transport (0.1-1 m/s), not a vessel turned about its lip or middle
SLOSH_RATE_PER_S_RAD = 0.5


def reagent_names() -> tuple[str, ...]:
    """The reagents the lab stocks, in ``models/reagents.json`` order (scene draws index into it)."""
    return tuple(load_reagents().reagents)


def reagent(name: str) -> Reagent:
    """Look a reagent up in ``models/reagents.json``. Raises ValueError listing the known ones."""
    try:
        return load_reagents().get(name)
    except KeyError:
        raise ValueError(f"unknown reagent {name!r}; reagents: {', '.join(reagent_names())}") from None


def mass_g(parts_ml: dict[str, float]) -> float:
    """Mass (g) of ``parts_ml`` (ml per reagent)."""
    return sum(v * reagent(r).density_g_ml for r, v in parts_ml.items())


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
        return mass_g(self.parts_ml)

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
    def of_kind(kind: LabwareKind) -> VesselShape:
        """The shape of a registry vessel kind. Raises ValueError for a kind without capacity."""
        return VesselShape(kind.height_m, vessel_geometry.interior_radius_m(kind), kind.opening_radius_m)

    @property
    def capacity_ml(self) -> float:
        return math.pi * self.radius_m**2 * self.height_m * 1e6


def retained_volume_ml(shape: VesselShape, tilt_rad: float) -> float:
    """Largest volume (ml) ``shape`` holds tilted by ``tilt_rad`` (``models.vessels.retained_volume_ml``)."""
    return vessel_geometry.retained_volume_ml(shape.radius_m, shape.height_m, tilt_rad)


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
    """Contents of every vessel plus what was spilled, supplied by the pump and drained (ml per reagent)."""

    contents: dict[str, Contents]
    shapes: dict[str, VesselShape]
    spilled_ml: dict[str, float] = field(default_factory=dict)
    spilled_by: dict[str, float] = field(default_factory=dict)
    poured_into: dict[str, float] = field(default_factory=dict)
    dispensed_ml: dict[str, float] = field(default_factory=dict)
    drained_ml: dict[str, float] = field(default_factory=dict)

    @property
    def total_mass_g(self) -> float:
        """Liquid in the lab (g): in the vessels plus spilled."""
        return sum(c.mass_g for c in self.contents.values()) + mass_g(self.spilled_ml)

    @property
    def balance_g(self) -> float:
        """``total_mass_g`` + drained - dispensed (g): constant, whatever the lab does."""
        return self.total_mass_g + mass_g(self.drained_ml) - mass_g(self.dispensed_ml)

    def supply(self, target: str | None, reagent_name: str, volume_ml: float, temp_c: float) -> None:
        """The pump delivers ``volume_ml`` of ``reagent_name`` into ``target``, or onto the floor (None:
        spilled, from source ``pump``)."""
        reagent(reagent_name)
        self.dispensed_ml[reagent_name] = self.dispensed_ml.get(reagent_name, 0.0) + volume_ml
        if target is None:
            self._spill("pump", {reagent_name: volume_ml})
        else:
            self.contents[target].add({reagent_name: volume_ml}, temp_c)

    def drain(self, vessel: str) -> dict[str, float]:
        """Empty ``vessel`` down the drain; returns the removed parts (ml per reagent)."""
        c = self.contents[vessel]
        parts = {r: p for r, p in c.parts_ml.items() if p > 0}
        c.parts_ml.clear()
        for r, p in parts.items():
            self.drained_ml[r] = self.drained_ml.get(r, 0.0) + p
        return parts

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
