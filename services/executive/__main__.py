"""``python -m services.executive``: runs workflows from one sentence (see ``service.py``).

The lab notebook starts from the sim's declared inventory (``sim/rpc/manifest``: what was put in
each vessel at the last reset, as a chemist would key it in) and is reloaded when the lab is
reset; between resets the executive keeps it up to date from what it measured.
"""

from __future__ import annotations

import sys
import threading

from schemas import sim
from schemas.llm import InventoryItem
from services.executive.adapters import to_plan_request
from services.executive.notebook import Notebook
from services.executive.ports import PortError
from services.executive.service import bus_ports, wire
from services.runtime import RpcError, ServiceContext, run_service


class ManifestNotebook(Notebook):
    """A notebook that reloads the sim's declared inventory whenever the lab was reset."""

    def __init__(self, ctx: ServiceContext) -> None:
        super().__init__()
        self.ctx = ctx
        self._stamp: tuple[int | None, int] | None = None
        self._reload_lock = threading.Lock()

    def inventory(self) -> tuple[InventoryItem, ...]:
        try:
            m = self.ctx.bus.call(sim.MANIFEST, sim.ManifestRequest(), timeout_s=5)
        except RpcError as exc:
            raise PortError(exc.error) from None
        with self._reload_lock:
            key = (m.seed, m.header.stamp_ns)
            if key != self._stamp:
                self.load(m.items)
                self._stamp = key
                self.ctx.log.info("notebook loaded from the manifest of reset seed=%s (%d items)", m.seed,
                                  len(m.items))
        return super().inventory()


def setup(ctx: ServiceContext) -> None:
    wire(ctx, bus_ports(ctx, to_plan_request, ManifestNotebook(ctx)))


def main() -> int:
    return run_service("executive", setup, summary="one sentence in (lab/executive/rpc/run), progress events and "
                       "a final report out")


if __name__ == "__main__":
    sys.exit(main())
