"""``python -m services.executive``: runs workflows from one sentence (see ``service.py``).

The lab notebook starts from the sim's declared inventory (``sim/rpc/manifest``: what was put in
each vessel at the last reset, as a chemist would key it in) and is reloaded when the lab is
reset; between resets the executive keeps it up to date from what it measured.

Environment: ``AUTOCHEM_EXECUTIVE_JOURNAL``, the file that keeps what it committed (runs started and
reported, procedures done) across a restart (``journal.py``; compose: /state/executive.jsonl; unset:
memory only), plus the bus variables of ``services.runtime.config``.
"""

from __future__ import annotations

import sys
import threading

from schemas import sim
from schemas.executive import PourOutcome
from schemas.llm import InventoryItem, Step
from services.executive.adapters import to_plan_request
from services.executive.journal import Journal, ManifestStamp, Recovered, StepDone, journal_from_env
from services.executive.notebook import Notebook
from services.executive.ports import PortError
from services.executive.service import bus_ports, wire
from services.runtime import RpcError, ServiceContext, run_service
from services.runtime.watch import AliveWatch

ENVIRONMENT = (("AUTOCHEM_EXECUTIVE_JOURNAL", "the file that keeps runs and notebook entries across a restart "
                "(unset: memory only)"),)


class ManifestNotebook(Notebook):
    """A notebook that reloads the sim's declared inventory whenever the lab was reset, journals
    every procedure it records, and re-applies those the journal held for the current reset."""

    def __init__(self, ctx: ServiceContext, journal: Journal | None = None, recovered: Recovered | None = None) -> None:
        super().__init__()
        self.ctx = ctx
        self._stamp: ManifestStamp | None = None
        self._reload_lock = threading.Lock()
        self.journal = journal or Journal(None)
        self._recovered = recovered or Recovered()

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
                again = self._recovered.steps_since(key)
                for done in again:
                    super().apply(done.step, done.pour)
                self.ctx.log.info("notebook loaded from the manifest of reset seed=%s (%d items; %d procedures "
                                  "re-applied from the journal)", m.seed, len(m.items), len(again))
        return super().inventory()

    def apply(self, step: Step, pour: PourOutcome | None) -> None:
        if self._stamp is not None:
            self.journal.append(StepDone(manifest=self._stamp, step=step, pour=pour))
        super().apply(step, pour)


def setup(ctx: ServiceContext) -> None:
    journal = journal_from_env(ctx.env)
    recovered = journal.recover()
    if journal.path is not None:
        ctx.log.info("journal %s: %d reports and %d notebook entries recovered", journal.path,
                     len(recovered.reports), len(recovered.steps))
    watch = AliveWatch(ctx.bus)
    notebook = ManifestNotebook(ctx, journal, recovered)
    wire(ctx, bus_ports(ctx, to_plan_request, notebook, watch), watch, journal, recovered)


def main() -> int:
    return run_service("executive", setup, summary="one sentence in (lab/executive/rpc/run), progress events and "
                       "a final report out", variables=ENVIRONMENT)


if __name__ == "__main__":
    sys.exit(main())
