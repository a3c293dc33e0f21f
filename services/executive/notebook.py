"""The lab notebook: what each vessel is known to hold, kept by the executive.

A real lab knows what it put in its vessels; perception cannot see liquid. The notebook starts
from the lab's declared inventory (``load``) and is kept up to date by what the executive itself
did: measured pours move liquid, Add brings it, CleanVessel empties.
"""

from __future__ import annotations

import threading

from models import load_reagents
from schemas.executive import PourOutcome
from schemas.llm import Add, CleanVessel, InventoryItem, Step, Transfer


class Notebook:
    """Thread-safe inventory. ``density_g_per_ml`` raises KeyError naming an unknown reagent."""

    def __init__(self, items: tuple[InventoryItem, ...] = ()) -> None:
        self._lock = threading.Lock()
        self._items: dict[str, InventoryItem] = {}
        self.load(items)

    def load(self, items: tuple[InventoryItem, ...]) -> None:
        with self._lock:
            self._items = {it.id: it for it in items}

    def inventory(self) -> tuple[InventoryItem, ...]:
        with self._lock:
            return tuple(self._items.values())

    def density_g_per_ml(self, reagent: str | None) -> float:
        if reagent is None:
            raise KeyError("the source vessel's reagent is not in the notebook; its density is unknown")
        return load_reagents().get(reagent).density_g_ml

    def _set(self, vessel: str, volume_ml: float, reagent: str | None) -> None:
        old = self._items.get(vessel)
        if old is None:
            return
        self._items[vessel] = InventoryItem(id=old.id, kind=old.kind, volume_ml=round(max(volume_ml, 0.0), 6),
                                            reagent=reagent if volume_ml > 1e-9 else None)

    def apply(self, step: Step, pour: PourOutcome | None) -> None:
        """Record a finished procedure. A Transfer moves what the scale measured, not what was asked."""
        with self._lock:
            match step:
                case Transfer(from_vessel=a, to_vessel=b) if pour is not None and a in self._items:
                    src = self._items[a]
                    ml = pour.poured_g / self.density_g_per_ml(src.reagent)
                    spilled_ml = (pour.spill_g or 0.0) / self.density_g_per_ml(src.reagent)
                    self._set(a, src.volume_ml - ml - spilled_ml, src.reagent)
                    dst = self._items.get(b)
                    if dst is not None:
                        self._set(b, dst.volume_ml + ml, dst.reagent or src.reagent)
                case Add(vessel=v, reagent=r, volume_ml=ml) if v in self._items:
                    it = self._items[v]
                    self._set(v, it.volume_ml + ml, it.reagent or r)
                case CleanVessel(vessel=v):
                    self._set(v, 0.0, None)
