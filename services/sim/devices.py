"""The lab's stand-ins for equipment the executive needs beyond the arm: a dosing pump over the
scale (Add), a drain-and-rinse (CleanVessel), and the declared inventory (the lab notebook).

- **Dosing pump** (``dispense_start``): a fixed nozzle over the scale plate, fed from a reagent
  reservoir, delivering at a constant ``flow_ml_s`` (at most ``MAX_FLOW_ML_S``; a bench-top
  peristaltic or gear pump runs 0.1-5 ml/s). It adds liquid to the vessel standing on the scale
  every device tick, so the scale sees the dose through its force sensor with its own settling
  and latency; it stops by itself at the requested volume or on ``dispense_stop``. Liquid that
  leaves the nozzle while no vessel is under it is spilled (source ``pump``); the pump does not
  know the vessel, so an overdose overflows the rim and is spilled like any other spill.
- **Drain** (``drain``): empties a standing vessel where it is and, with a solvent, rinses it
  (the rinse goes in and down the drain too). It takes no sim time: a real rinse station takes
  some seconds, which no skill here waits on. Removed liquid counts as drained, never as spilled.
- **Manifest** (``manifest``): the inventory as declared at the last reset, what a chemist keys
  into the lab notebook. Declared, not sensed: it does not follow pours or doses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models import load_labware
from schemas.llm import InventoryItem
from schemas.sim import DispenseResult, DrainReply, Manifest
from services.sim.base import LabBase, SimError
from services.sim.liquid import reagent, reagent_names

MAX_FLOW_ML_S = 5.0


@dataclass
class _Dose:
    vessel: str
    reagent: str
    requested_ml: float
    flow_ml_s: float
    delivered_ml: float = 0.0
    spilled_ml: float = 0.0
    result: DispenseResult | None = None


class DevicesMixin(LabBase):
    _dose: _Dose | None
    _declared: dict[str, tuple[str | None, float]]
    _scale_xy: np.ndarray
    _scale_half: np.ndarray
    _scale_top: float
    _vessel_ids: np.ndarray
    _vessel_half_h: np.ndarray
    seed: int | None

    def _update_masses(self) -> None:
        raise NotImplementedError

    def vessel_on_scale(self) -> str | None:
        """The vessel standing on the scale plate (centre over the plate, base within 1 cm), if any."""
        p = self.d.xpos[self._vessel_ids]
        over = np.all(np.abs(p[:, :2] - self._scale_xy) < self._scale_half, axis=1)
        seated = np.abs(p[:, 2] - self._vessel_half_h - self._scale_top) < 0.01
        hits = np.flatnonzero(over & seated)
        return self.scene.vessels[int(hits[0])] if len(hits) else None

    def _vessel(self, name: str, what: str) -> None:
        if name not in self._spec:
            raise SimError("unknown_object", f"{what}: unknown object {name!r}", name)
        if name not in self.liquid.contents:
            raise SimError("invalid_request", f"{what}: {name} is a {self._spec[name].primitive}, not a vessel", name)

    def dispense_start(self, vessel: str, reagent_name: str, volume_ml: float, flow_ml_s: float) -> None:
        """Start the pump into ``vessel`` (it must stand on the scale). Raises SimError: unknown vessel
        or reagent, a dose already running, a bad volume or flow. Like a real pump it does not check
        the room left: an overdose overflows over the rim and is spilled (and measured)."""
        self._vessel(vessel, "dispense")
        if self._dose is not None and self._dose.result is None:
            raise SimError("invalid_request", f"dispense: the pump is busy dosing {self._dose.vessel}")
        try:
            reagent(reagent_name)
        except ValueError as e:
            raise SimError("invalid_request", f"dispense: {e}") from None
        if not (math.isfinite(volume_ml) and volume_ml > 0):
            raise SimError("invalid_request", f"dispense: volume_ml must be > 0, got {volume_ml}")
        if not 0 < flow_ml_s <= MAX_FLOW_ML_S:
            raise SimError("invalid_request", f"dispense: flow_ml_s must be in (0, {MAX_FLOW_ML_S:g}], got {flow_ml_s}")
        on = self.vessel_on_scale()
        if on != vessel:
            where = f"the scale holds {on}" if on else "nothing stands on the scale"
            raise SimError("infeasible", f"dispense: {vessel} is not on the scale ({where})", vessel)
        self._dose = _Dose(vessel, reagent_name, volume_ml, flow_ml_s)

    def _pump_tick(self, dt: float) -> None:
        dose = self._dose
        if dose is None or dose.result is not None:
            return
        amount = min(dose.flow_ml_s * dt, dose.requested_ml - dose.delivered_ml)
        target = dose.vessel if self.vessel_on_scale() == dose.vessel else None
        self.liquid.supply(target, dose.reagent, amount, self.config.hotplate.ambient_c)
        dose.delivered_ml += amount
        if target is None:
            dose.spilled_ml += amount
        self._update_masses()
        if dose.delivered_ml >= dose.requested_ml - 1e-12:
            dose.result = self._dose_result(dose, True)

    def _dose_result(self, dose: _Dose, completed: bool, detail: str = "") -> DispenseResult:
        return DispenseResult(
            header=self._header(), goal_id="", vessel=dose.vessel, reagent=dose.reagent,
            requested_ml=dose.requested_ml, dispensed_ml=dose.delivered_ml, spilled_ml=dose.spilled_ml,
            completed=completed, detail=detail,
        )

    def dispense_stop(self, detail: str = "stopped") -> DispenseResult | None:
        """Stop the pump now; returns the running dose's result (``completed=False``), None when idle."""
        dose = self._dose
        if dose is None or dose.result is not None:
            return None
        dose.result = self._dose_result(dose, False, detail)
        return dose.result

    def dispense_result(self) -> DispenseResult | None:
        """The last dose's result once it has ended, else None."""
        return None if self._dose is None else self._dose.result

    def drain(self, vessel: str, solvent: str | None = None, rinse_ml: float = 10.0) -> DrainReply:
        """Empty ``vessel`` in place, then rinse it with ``rinse_ml`` of ``solvent`` (if given).
        Raises SimError: unknown or held vessel, unknown solvent, a rinse that does not fit."""
        self._vessel(vessel, "drain")
        if self.held == vessel:
            raise SimError("invalid_request", f"drain: {vessel} is held by the gripper; set it down first", vessel)
        if self._dose is not None and self._dose.result is None and self._dose.vessel == vessel:
            raise SimError("invalid_request", f"drain: the pump is dosing into {vessel}; stop it first", vessel)
        cap = self.liquid.shapes[vessel].capacity_ml
        if solvent is not None:
            try:
                reagent(solvent)
            except ValueError as e:
                raise SimError("invalid_request", f"drain: solvent: {e}") from None
            if not 0 <= rinse_ml <= cap:
                raise SimError("invalid_request", f"drain: rinse_ml must be in [0, {cap:g}] for {vessel}, got {rinse_ml}")
        parts = self.liquid.drain(vessel)
        rinsed = 0.0
        if solvent is not None and rinse_ml > 0:
            self.liquid.supply(vessel, solvent, rinse_ml, self.config.hotplate.ambient_c)
            self.liquid.drain(vessel)
            rinsed = rinse_ml
        self.liquid.contents[vessel].temp_c = self.config.hotplate.ambient_c
        self._update_masses()
        return DrainReply(header=self._header(), vessel=vessel, drained_ml=sum(parts.values()), rinse_ml=rinsed,
                          drained_parts_ml=parts)

    def manifest(self) -> Manifest:
        """The inventory declared at the last reset (every labware object, in registry order)."""
        lw = load_labware()
        items = []
        for o in self.scene.objects:
            r, v = self._declared.get(o, (None, 0.0))
            items.append(InventoryItem(id=o, kind=lw.kind_of(o), volume_ml=v, reagent=r if v > 0 else None))
        return Manifest(header=self._header(), seed=self.seed, items=tuple(items))

    def _declare(self) -> None:
        """Record the inventory as set up by this reset (called once per reset)."""
        names = set(reagent_names())
        self._declared = {}
        for v, c in self.liquid.contents.items():
            rs = [r for r, p in c.parts_ml.items() if p > 0 and r in names]
            self._declared[v] = (rs[0] if rs else None, c.volume_ml)
