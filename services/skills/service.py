"""The skills' bus shell: every skill an action (accepted, progress, one done), one at a time.

    python -m services.skills

``stop`` halts the arm, the pump and the hotplate at once and ends the running goal as
``cancelled``; so does the loss of the executive or the sim while a goal runs (their liveliness
tokens, watched). ``status`` reports the mounted tool, the joints and the running goal.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from schemas import skills as sk
from schemas.base import Error
from services.runtime import ServiceContext, ServiceError
from services.runtime.action import ActionRunner
from services.runtime.watch import AliveWatch
from services.skills import devices
from services.skills.execution import execute_plan
from services.skills.lab_bus import LabBus
from services.skills.ports import SkillError
from services.skills.toolchange import change_tool


def _done(goal_id: str, skill: str, error: Error | None, result: Any) -> sk.SkillDone:
    return sk.SkillDone(goal_id=goal_id, skill=skill, ok=error is None, error=error,
                        result=result if isinstance(result, sk.SkillResult) else sk.SkillResult())


class Skills:
    """Binds each skill rpc to the core over ``lab``; ``runner`` serialises the goals."""

    def __init__(self, ctx: ServiceContext, lab: LabBus) -> None:
        self.ctx, self.lab = ctx, lab
        self.runner = ActionRunner(ctx.bus, sk.DONE, _done)

    def _start(self, skill: str, fn: Callable[[], sk.SkillResult]) -> sk.Accepted:
        def run() -> sk.SkillResult:
            self.lab.stopped.clear()
            t0 = time.monotonic()
            try:
                res = fn()
            except SkillError as exc:
                raise ServiceError(exc.error) from None
            return sk.SkillResult(**{**{f: getattr(res, f) for f in res.__struct_fields__},
                                     "duration_s": round(time.monotonic() - t0, 3)})
        goal = self.runner.start(run, name=skill)
        return sk.Accepted(goal_id=goal, skill=skill)

    def change_tool(self, req: sk.ChangeTool) -> sk.Accepted:
        def run() -> sk.SkillResult:
            change_tool(self.lab, self.lab, req.tool)
            return sk.SkillResult(mounted_tool=self.lab.tool_state().mounted)
        return self._start("change_tool", run)

    def execute(self, req: sk.Execute) -> sk.Accepted:
        accepted = self._start("execute", lambda: sk.SkillResult(pour=execute_plan(self.lab, self.lab, self.lab,
                                                                                   req.plan, req.pour)))
        self.ctx.bus.publish(sk.EXECUTING, sk.Executing(goal_id=accepted.goal_id, plan=req.plan))
        return accepted

    def dispense(self, req: sk.Dispense) -> sk.Accepted:
        return self._start("dispense", lambda: sk.SkillResult(reached=devices.dispense(
            self.lab, self.lab, self.lab, req.vessel, req.reagent, req.volume_ml)))

    def stir(self, req: sk.StirGoal) -> sk.Accepted:
        return self._start("stir", lambda: sk.SkillResult(reached=devices.stir(self.lab, self.lab, req.vessel,
                                                                               req.rpm, req.time_s)))

    def heat(self, req: sk.HeatGoal) -> sk.Accepted:
        return self._start("heat", lambda: sk.SkillResult(reached=devices.heat(
            self.lab, self.lab, self.lab, req.vessel, req.temp_c, req.time_s)))

    def clean(self, req: sk.CleanGoal) -> sk.Accepted:
        def run() -> sk.SkillResult:
            self.lab.drain(req.vessel)
            return sk.SkillResult()
        return self._start("clean", run)

    def stop(self, req: sk.StopRequest) -> sk.StopReply:
        """Stop the arm, the pump and the hotplate, each tried even when one before it fails."""
        running = self.runner.running
        self.lab.stopped.set()
        first: SkillError | None = None
        for off in (self.lab.stop, self.lab.stop_dispense, lambda: self.lab.hotplate(None, 0.0)):
            try:
                off()
            except SkillError as exc:
                self.ctx.log.error("stop (%s): %s", req.reason, exc)
                first = first or exc
        if first is not None:
            raise ServiceError(first.error)
        return sk.StopReply(stopped_goal=running)

    def lost(self, service: str) -> None:
        """The service that commands the skills (the executive) or the lab (the sim) went away while a
        skill ran: stop everything now, on a thread of its own (this runs on Zenoh's)."""
        if service in ("executive", "sim") and self.runner.running is not None:
            reason = f"the {service} service went away"
            self.ctx.log.warning("%s during goal %s: stopping", reason, self.runner.running)
            threading.Thread(target=self._stop_quietly, args=(reason,), name="lost-stop", daemon=True).start()

    def _stop_quietly(self, reason: str) -> None:
        try:
            self.stop(sk.StopRequest(reason=reason))
        except ServiceError:  # already logged; with the sim gone there is nothing left to stop
            pass

    def status(self, _: sk.SkillStatusRequest) -> sk.SkillStatus:
        try:
            return sk.SkillStatus(mounted_tool=self.lab.tool_state().mounted, q_rad=self.lab.joints(),
                                  running_goal=self.runner.running)
        except SkillError as exc:
            raise ServiceError(exc.error) from None


def setup(ctx: ServiceContext) -> None:
    watch = AliveWatch(ctx.bus)
    lab = LabBus(ctx.bus, watch=watch)
    s = Skills(ctx, lab)
    watch.on_lost(s.lost)
    bus = ctx.bus
    bus.serve(sk.CHANGE_TOOL, s.change_tool)
    bus.serve(sk.EXECUTE, s.execute)
    bus.serve(sk.DISPENSE, s.dispense)
    bus.serve(sk.STIR, s.stir)
    bus.serve(sk.HEAT, s.heat)
    bus.serve(sk.CLEAN, s.clean)
    bus.serve(sk.STOP, s.stop)
    bus.serve(sk.STATUS, s.status)
