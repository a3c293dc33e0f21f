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
from schemas.perception import WorldState
from schemas.planner import Goal, PlanRequest
from services.executive.notebook import Notebook
from services.executive.ports import Joints, PortError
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


# The vessel must stay within 5 deg of upright while it is carried; the plan keeps the grasped
# pose within this, leaving the rest for what the plan cannot see: the vessel settling in the
# fingers and the arm's tracking. Measured on the MuJoCo sim: a side-grasped beaker carried on a
# plan whose worst planned tilt stays under 5 deg tilted 5.65 deg (the end-to-end test's watch).
PLANNED_CARRY_TILT_DEG = 3.0


def to_plan_request(world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> PlanRequest:
    return PlanRequest(world=world, goal=goal, tool=tool, q_start_rad=q_start, seed=seed,
                       max_tilt_deg=PLANNED_CARRY_TILT_DEG)


def setup(ctx: ServiceContext) -> None:
    wire(ctx, bus_ports(ctx, to_plan_request, ManifestNotebook(ctx)))


def main() -> int:
    return run_service("executive", setup)


if __name__ == "__main__":
    sys.exit(main())
