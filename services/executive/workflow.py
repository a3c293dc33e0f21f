"""The paper's Algorithm 1: generate, validate, then for every procedure reason, rearrange, change
tool, ground, plan and execute — halting with a diagnostic, before anything moves, on a bad
instruction, and after the failed step on an unrecoverable failure.

Per procedure P_i with successor P_{i+1}:
  1. ground the World State (the reasoner needs the obstacle layout);
  2. (T_m, b_r, T_a, G*) = reason(P_i, P_{i+1}, layout); then, before anything of P_i moves, the
     planner's feasibility test of P_i's first plan: a block of it that no draw can do because of
     fixed equipment (the stirrer, the scale, a tool in the rack) and no movable neighbour refuses
     P_i (``infeasible``, naming the equipment), as no rearrangement can help;
  3. if b_r: change to T_a; for each obstacle: ground, plan Pick-MoveHolding-Place to G*, execute;
  4. change to T_m; ground again; plan P_i (up to PLAN_ATTEMPTS tries); execute through skills.
     Before a plan, the planner's feasibility test names the neighbours without which some block of
     it (a grasp, a placement) has no clear keyframes; the reasoner finds each a cell and it is moved
     there first (at most FEASIBILITY_MOVES per procedure). A plan (of P_i or of a rearrangement)
     that fails reaching into an object P_i does not handle has that object moved out of the way,
     found a cell by the reasoner, and is planned again (at most REPLAN_ROUNDS objects per
     procedure); one that fails against fixed equipment is final;
  5. the device part of P_i (pour on the scale is inside execute; stir, heat, add, clean after).
A Transfer pours closed-loop on the scale, so a receiving vessel that stands elsewhere is first
carried onto the scale (with the tool a Move of it takes), after any rearrangement; an object standing
on the scale is moved off first (the feasibility test names it), to a cell the reasoner finds for
the Transfer and the procedure after it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Literal

import msgspec

from schemas.base import Error, Pose
from schemas.executive import PourOutcome, RunProgress, RunReport, StepReport
from schemas.llm import (
    Add,
    Clarification,
    CleanVessel,
    HeatChill,
    Move,
    Reading,
    Rearrangement,
    ReasonRequest,
    Step,
    Stir,
    ToolChoice,
    Transfer,
)
from schemas.perception import ObjectState, WorldState
from schemas.planner import FeasibilityReply, Goal, MoveGoal, ParkGoal, PlanReply
from schemas.skills import PourSpec
from services.executive.ports import Joints, Lab, Language, Perception, Planner, PortError, Skills
from services.executive.steps import STIR_BAR, StepLog, goal_for, layout_of, onto, refuse_fixed, step_objects

PLAN_ATTEMPTS = 3
REPLAN_ROUNDS = 2
"""How many objects a step's failed plans may have moved out of the way before the step fails."""
FEASIBILITY_MOVES = 2
"""How many objects the planner's feasibility test may have moved out of a procedure's way."""
CELLS_PER_MOVE = PLAN_ATTEMPTS
"""How many cells a rearrangement's Move is planned to, one attempt each, before the step fails."""
# a pour further off its target than this fails its step (the pouring goal of the issue): what is
# in the receiving vessel is then not what the protocol says, and the next step must not build on it
POUR_TOLERANCE_G = 0.2
CARRY_TOOL = "three_finger"
"""The tool that carries a cylindrical vessel upright by a top grasp (the reasoner's rule for Move)."""


class Cancelled(Exception):
    pass


class Workflow:
    """One run. ``progress`` receives every phase as it starts; ``cancel`` stops the run between
    phases (and the service shell also calls ``skills.stop()`` to stop a motion in flight)."""

    def __init__(self, run_id: str, *, language: Language, perception: Perception, planner: Planner,
                 skills: Skills, lab: Lab, progress: Callable[[RunProgress], None],
                 cancel: threading.Event | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.run_id = run_id
        self.language, self.perception, self.planner, self.skills, self.lab = language, perception, planner, skills, lab
        self._progress = progress
        self.cancel = cancel or threading.Event()
        self._clock = clock
        self._t0 = clock()
        self.moved = False
        self.seed = 0
        # objects this run has moved and not seen since: perception must see them again at the next
        # boundary (everything else may keep its last validated pose while the arm hides it)
        self._unseen_moved: set[str] = set()
        self._placed: dict[str, Pose] = {}  # where the last plan that moved each object put it
        self._summary = ""  # the protocol of this run in plain words, once there is one
        self._executed = 0  # plans executed so far: a feasibility reply holds until the next one
        self._checked: tuple[int, Goal, str, Joints, FeasibilityReply] | None = None

    def _phase(self, step: int, operator: str, phase: str, detail: str = "") -> None:
        if self.cancel.is_set():
            raise Cancelled
        self._progress(RunProgress(run_id=self.run_id, step=step, operator=operator, phase=phase,  # type: ignore[arg-type]
                                   elapsed_s=round(self._clock() - self._t0, 4), detail=detail))

    def run(self, text: str, reading: Reading | None = None) -> RunReport:
        """Run the instruction to the end, or (``reading``) the reading of it the user chose from an
        earlier report's clarification. Never raises for a service failure: the report says it."""
        xdl = ""
        logs: list[StepLog] = []
        steps: tuple[Step, ...] = ()
        self._summary = ""
        try:
            inventory = self.lab.inventory()
            if reading is None:
                self._phase(0, "", "generate", text)
                gen = self.language.generate(text, inventory)
                if gen.protocol is None:
                    err = gen.error or Error(code="invalid_request", message="the generator produced no protocol")
                    return self._end("failed", text, xdl, logs, steps, err, gen.clarification)
                xdl, steps, self._summary = gen.protocol.xdl, gen.protocol.steps, gen.protocol.summary
            else:
                self._phase(0, "", "generate", f"the chosen reading: {reading.text}")
                if reading.missing or not reading.xdl:
                    err = Error(code="invalid_request", field="reading", message=f"the reading {reading.text!r} "
                                f"still lacks {', '.join(reading.missing) or 'its XDL'}: give the value in the instruction")
                    return self._end("failed", text, xdl, logs, steps, err)
                xdl, steps, self._summary = reading.xdl, reading.steps, reading.text
            self._phase(0, "", "validate", f"about to run, once valid: {self._summary or f'{len(steps)} steps'}")
            check = self.language.validate(xdl, inventory)
            if not check.ok:
                first = check.issues[0]
                err = Error(code="infeasible" if first.layer == "feasibility" else
                            "unknown_object" if first.layer == "existence" else "invalid_request",
                            message=first.message, step=first.step, object_id=first.object_id,
                            field=first.attribute, service="llm")
                return self._end("failed", text, xdl, logs, steps, err)
            if reading is not None:
                # what runs is what the XDL says, and the XDL must say what the reading showed the user
                parsed = check.protocol.steps if check.protocol is not None else ()
                if parsed != reading.steps:
                    err = Error(code="invalid_request", field="reading", message="the reading's XDL does not "
                                "say what its steps say; choose the reading again from the report")
                    return self._end("failed", text, xdl, logs, steps, err)
                self._summary = check.protocol.summary if check.protocol and check.protocol.summary else reading.text
            for i, step in enumerate(steps, start=1):
                log = StepLog(i, type(step).__name__)
                logs.append(log)
                try:
                    self._procedure(i, step, steps[i] if i < len(steps) else None, log)
                    self.lab.apply(step, log.pour)
                except PortError as exc:
                    if self.cancel.is_set():  # the call was abandoned for the cancel (or a halt)
                        raise Cancelled from None
                    e = exc.error
                    err = Error(code=e.code, message=f"step {i} ({log.operator}): {e.message}", field=e.field,
                                object_id=e.object_id, step=i, service=e.service, request_id=e.request_id)
                    return self._end("failed", text, xdl, logs, steps, err)
        except (Cancelled, PortError) as exc:  # a PortError here: generate, validate or the inventory failed
            if isinstance(exc, PortError) and not self.cancel.is_set():
                return self._end("failed", text, xdl, logs, steps, exc.error)
            self.skills.stop()
            return self._end("cancelled", text, xdl, logs, steps,
                             Error(code="cancelled", message="the run was cancelled; the arm is stopped"))
        return self._end("succeeded", text, xdl, logs, steps, None)

    def _procedure(self, i: int, step: Step, nxt: Step | None, log: StepLog) -> None:
        op = log.operator
        targets = step_objects(step)
        log.targets = targets
        self._phase(i, op, "ground", "before reasoning")
        world = self._ground(i, op, targets)
        self._phase(i, op, "reason")
        decision = self.language.reason(ReasonRequest(current=step, next=nxt, objects=layout_of(world)))
        log.decision = decision
        self._refuse_if_fixed(i, op, step, world, decision.main_tool)
        if decision.rearrange and decision.rearrangements:
            for r in decision.rearrangements:
                self._rearrange(i, op, r, log, step, nxt)
        if isinstance(step, Transfer):
            self._onto_scale(i, op, step, nxt, log)
        if decision.main_tool is not None:
            self._tool(i, op, decision.main_tool, log)
        self._phase(i, op, "ground", "before planning")
        world = self._ground(i, op, targets)
        goal = goal_for(step, world)
        if goal is not None:
            if decision.main_tool is None:
                raise PortError(Error(code="internal", message=f"{op} needs motion but the reasoner chose no tool"))
            plan = self._plan_learning(i, op, step, nxt, world, goal, decision.main_tool, log)
            log.pour = self._execute(i, op, plan, self._pour_spec(step) if isinstance(step, Transfer) else None)
            if log.pour is not None and abs(log.pour.error_g) > POUR_TOLERANCE_G:
                raise PortError(Error(code="execution_failed", object_id=step.to_vessel if isinstance(step, Transfer)
                                      else None, service="skills",
                                      message=f"poured {log.pour.poured_g:.3f} g for a target of "
                                      f"{log.pour.target_g:.3f} g (tolerance {POUR_TOLERANCE_G:g} g)"))
        match step:
            case Add(vessel=v, reagent=reagent, volume_ml=ml):
                self._phase(i, op, "execute", f"dispense {ml:g} mL of {reagent} into {v}")
                self.skills.add(v, reagent, ml)
            case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
                self._phase(i, op, "execute", f"stir {v} at {rpm:g} rpm for {t:g} s")
                self.skills.stir(v, rpm, t)
            case HeatChill(vessel=v, temp_c=c, time_s=t):
                self._phase(i, op, "execute", f"hold {v} at {c:g} °C for {t:g} s")
                self.skills.heat(v, c, t)
            case CleanVessel(vessel=v):
                self._phase(i, op, "execute", f"clean {v}")
                self.skills.clean(v)

    def _rearrange(self, i: int, op: str, r: Rearrangement, log: StepLog, step: Step, nxt: Step | None) -> None:
        """Carry ``r.object_id`` to ``r.target_cell`` with ``r.tool``, and note it in the step's report.
        A cell that no plan of the Move reaches (one attempt a cell) is marked unavailable and the
        reasoner finds the object another, as for ``step`` and ``nxt``, up to CELLS_PER_MOVE cells:
        a box that barely fits between its new neighbours fails every seed there, and fits elsewhere."""
        tried: list[str] = []
        why = r.reason
        while True:
            self._tool(i, op, r.tool, log)
            self._phase(i, op, "ground", f"before moving {r.object_id}")
            world = self._ground(i, op, (r.object_id,))
            self._phase(i, op, "rearrange", f"{r.object_id} -> {r.target_cell} ({r.category}): {r.reason}")
            move = Move(object=r.object_id, place=r.target_cell)
            try:
                plan = self._plan_learning(i, op, move, None, world, MoveGoal(object_id=r.object_id, cell=r.target_cell),
                                           r.tool, log, attempts=1)
            except PortError as exc:
                tried.append(r.target_cell)
                if len(tried) >= CELLS_PER_MOVE or exc.error.object_id in {e.id for e in world.equipment}:
                    raise
                self._phase(i, op, "reason", f"no plan puts {r.object_id} in {', '.join(tried)}: finding it another cell")
                try:
                    again = self.language.reason(ReasonRequest(current=step, next=nxt, objects=layout_of(world),
                                                               blocking=(r.object_id,), unavailable_cells=tuple(tried)))
                except PortError:  # no other cell: the Move's own failure says what went wrong
                    raise exc from None
                other = next((x for x in again.rearrangements if x.object_id == r.object_id), None)
                if other is None:
                    raise
                r = msgspec.structs.replace(other, cause=r.cause, reason=f"{why}; no plan put it in {', '.join(tried)}")
                continue
            self._execute(i, op, plan, None)
            log.rearrangements.append(r)
            return

    def _plan_learning(self, i: int, op: str, step: Step, nxt: Step | None, world: WorldState, goal: Goal,
                       tool: str, log: StepLog, context: tuple[Step, Step | None] | None = None,
                       attempts: int = PLAN_ATTEMPTS) -> PlanReply:
        """The plan of ``step`` (a procedure, or the Move of a rearrangement), learning from its failures:
        when an attempt fails reaching into an object that neither ``step`` nor its procedure handles,
        the reasoner finds that object a cell (``ReasonRequest.blocking``), it is moved there, and
        ``step`` is planned again. A procedure moves at most REPLAN_ROUNDS objects so, its
        rearrangements' plans included. A failure against fixed equipment is final, and its message
        says that equipment is never moved; so is one whose blocker the reasoner leaves where it
        stands (planning the same scene again would meet it again). The reasoner finds the cells as
        for ``context`` (current and next procedure), ``(step, nxt)`` unless given: the carry of a
        receiving vessel onto the scale is reasoned about as its Transfer, so that what it moves
        keeps clear of the pour and of the procedure after it."""
        what = type(step).__name__
        targets = step_objects(step)
        current, after = context or (step, nxt)

        def movable_id(oid: str | None) -> str | None:
            ok = (oid is not None and oid in {o.id for o in world.objects} and oid not in targets
                  and oid not in log.targets and oid not in log.replanned and oid not in log.cleared)
            return oid if ok else None

        def movable(e: Error) -> str | None:
            # an object the feasibility test had moved may be moved once more: the reasoner's cell for
            # it can be in the way of the arm's links, which its footprint discs do not see
            oid = e.object_id
            ok = (oid is not None and oid in {o.id for o in world.objects} and oid not in targets
                  and oid not in log.targets and oid not in log.replanned and len(log.replanned) < REPLAN_ROUNDS)
            return oid if ok else None

        if self._clear_infeasible(i, op, current, after, world, goal, tool, log, movable_id):
            world, goal = self._regrounded(i, op, step, tool, goal, log, f"before planning {what}")
        while True:
            try:
                return self._plan(i, op, world, goal, tool, log, give_up=lambda e: movable(e) is not None,
                                  attempts=attempts)
            except PortError as exc:
                failure = exc.error
                blocker = movable(failure)
                if blocker is None:
                    if failure.object_id in {e.id for e in world.equipment}:
                        raise PortError(msgspec.structs.replace(
                            failure, message=f"{failure.message}; {failure.object_id} is fixed equipment, "
                            "which is never moved")) from None
                    raise
            log.replanned.append(blocker)
            self._phase(i, op, "reason", f"a plan of {what} reached into {blocker}: finding it a cell "
                        f"(replanning round {len(log.replanned)} of {REPLAN_ROUNDS})")
            if not self._move_out_of_the_way(i, op, current, after, world, (blocker,), "plan_failure", log):
                raise PortError(msgspec.structs.replace(
                    failure, message=f"{failure.message}; the reasoner moved nothing, so {blocker} stays in the way"))
            world, goal = self._regrounded(i, op, step, tool, goal, log, f"before planning {what} again")

    def _move_out_of_the_way(self, i: int, op: str, step: Step, nxt: Step | None, world: WorldState,
                             blocking: tuple[str, ...], cause: Literal["feasibility", "plan_failure"],
                             log: StepLog, moved: list[str] | None = None) -> bool:
        """Have the reasoner find each of ``blocking`` a cell (``ReasonRequest.blocking``, for ``cause``)
        and move it there, each id appended to ``moved`` once it is (the plans of the later moves see
        it); -> whether anything was moved."""
        decision = self.language.reason(ReasonRequest(current=step, next=nxt, objects=layout_of(world),
                                                      blocking=blocking, blocking_cause=cause))
        for r in decision.rearrangements:
            self._rearrange(i, op, r, log, step, nxt)
            if moved is not None:
                moved.append(r.object_id)
        return bool(decision.rearrangements)

    def _regrounded(self, i: int, op: str, step: Step, tool: str, goal: Goal, log: StepLog,
                    detail: str) -> tuple[WorldState, Goal]:
        """After moves out of ``step``'s way: ``tool`` mounted again, the World State grounded anew,
        and ``step``'s goal in it (``goal`` where it needs no World State)."""
        self._tool(i, op, tool, log)
        self._phase(i, op, "ground", detail)
        world = self._ground(i, op, step_objects(step))
        return world, goal_for(step, world) or goal

    def _clear_infeasible(self, i: int, op: str, step: Step, nxt: Step | None, world: WorldState, goal: Goal,
                          tool: str, log: StepLog, movable_id: Callable[[str | None], str | None]) -> bool:
        """Ask the planner's feasibility test of ``goal``; for each block that has no clear keyframes
        while a neighbour stands where it is (and has some without it), have the reasoner find the
        nearest such neighbour a cell and move it there (at most FEASIBILITY_MOVES per procedure).
        -> whether anything was moved. A planner that cannot run the test leaves the plan to find out."""
        what = type(step).__name__
        self._phase(i, op, "feasibility", f"{what} with {tool}")
        feas = self._feasibility(world, goal, tool)
        if isinstance(feas, Error):
            self._phase(i, op, "feasibility", f"not checked: {feas.message}")
            return False
        refuse_fixed(feas, what)
        chosen: list[str] = []
        for b in feas.blocks:
            if b.clear or not b.freed_by or set(b.freed_by) & set(chosen):
                continue
            oid = next((f for f in b.freed_by if movable_id(f) is not None), None)
            if oid is not None and len(log.cleared) + len(chosen) < FEASIBILITY_MOVES:
                chosen.append(oid)
                self._phase(i, op, "feasibility", f"{b.operator} of {b.object_id}: none of {b.drawn} draws has clear "
                            f"keyframes with {oid} where it stands; some have without it")
        if not chosen:
            return False
        self._phase(i, op, "reason", f"finding {', '.join(chosen)} a cell so that {what} can be done")
        return self._move_out_of_the_way(i, op, step, nxt, world, tuple(chosen), "feasibility", log, log.cleared)

    def _onto_scale(self, i: int, op: str, step: Transfer, nxt: Step | None, log: StepLog) -> None:
        """Carry the receiving vessel of ``step`` onto the scale unless it stands there already; what
        stands on the scale is moved off first, as any blocker of a plan is (``_plan_learning``)."""
        vessel = step.to_vessel
        self._phase(i, op, "ground", f"is {vessel} on the scale?")
        world = self._ground(i, op, (vessel,))
        goal = onto(vessel, "scale", world)
        if goal is None:
            return
        self._tool(i, op, CARRY_TOOL, log)
        self._phase(i, op, "rearrange", f"{vessel} -> scale (the pour is weighed there)")
        plan = self._plan_learning(i, op, Move(object=vessel, place="scale"), None, world, goal, CARRY_TOOL, log,
                                   context=(step, nxt))
        self._execute(i, op, plan, None)

    def _refuse_if_fixed(self, i: int, op: str, step: Step, world: WorldState, tool: ToolChoice | None) -> None:
        """Before anything of ``step`` moves: ask the planner's feasibility test of its first plan (the
        carry of a Transfer's receiving vessel onto the scale when it stands elsewhere, else the
        procedure's own goal) and refuse the step (``refuse_fixed``) when some block of it is
        impossible because of what never moves. A planner that cannot run the test leaves it to the
        test before the plan."""
        carry = onto(step.to_vessel, "scale", world) if isinstance(step, Transfer) else None
        goal, tool_name = (carry, CARRY_TOOL) if carry is not None else (goal_for(step, world), tool)
        if goal is None or tool_name is None:
            return
        self._phase(i, op, "feasibility", f"{type(goal).__name__} with {tool_name}: is fixed equipment in the way?")
        feas = self._feasibility(world, goal, tool_name)
        if isinstance(feas, Error):
            self._phase(i, op, "feasibility", f"not checked: {feas.message}")
            return
        refuse_fixed(feas, type(step).__name__)

    def _feasibility(self, world: WorldState, goal: Goal, tool: str) -> FeasibilityReply | Error:
        """The planner's feasibility test of ``goal`` with ``tool``; the last reply again when it was of
        the same goal, tool and arm configuration and no plan has been executed since (the scene is the
        same); the
        planner's Error when it cannot run the test."""
        q = self.skills.joints()
        if self._checked is not None and self._checked[:4] == (self._executed, goal, tool, q):
            return self._checked[4]
        try:
            feas = self.planner.feasibility(world, goal, tool, q, self.seed)
        except PortError as exc:
            return exc.error
        self._checked = (self._executed, goal, tool, q, feas)
        return feas

    def _pour_spec(self, step: Transfer) -> PourSpec:
        """The pour target from the notebook: the mass of ``volume_ml`` of what the source holds."""
        src = {it.id: it for it in self.lab.inventory()}.get(step.from_vessel)
        reagent = src.reagent if src is not None else None
        try:
            density = self.lab.density_g_per_ml(reagent)
        except KeyError as exc:
            raise PortError(Error(code="invalid_request", object_id=step.from_vessel,
                                  message=str(exc).strip("'\""))) from None
        assert src is not None and reagent is not None  # density_g_per_ml refuses an unknown reagent
        return PourSpec(target_g=round(step.volume_ml * density, 6), reagent=reagent, source=step.from_vessel,
                        source_volume_ml=src.volume_ml, target=step.to_vessel)

    def _ground(self, i: int, op: str, targets: tuple[str, ...]) -> WorldState:
        """The World State with ``targets`` and every object the run moved seen now; raises PortError
        with perception's error otherwise. One exception: an object this run put down that no
        camera has seen since and none sees now stands where its plan put it (as a target, with no
        margin, where the step handles it): the freshest knowledge of it there is. A neighbour or
        the stirrer often hides the tag of a vessel put back at a new yaw (8 of 90 sim runs of the
        paper's workflows stopped on such an object; of 5 re-run with only non-targets taken so, 4
        still stopped: a rearrangement or the step itself handled it). The progress
        says so; it stays required until a camera sees it again; if it is not where it was put,
        the grasp finds nothing and the skills stop the arm with that error. An object the run
        never moved must be seen."""
        tool = self.skills.mounted_tool()
        required = set(targets) | self._unseen_moved
        world = self.perception.ground(targets, tuple(sorted(required)), tool)
        hidden = {e.object_id for e in world.errors if e.code == "unavailable" and e.object_id
                  and e.object_id in self._unseen_moved and e.object_id in self._placed}
        if world.errors and len(hidden) == len(world.errors):
            self._phase(i, op, "ground", f"{', '.join(sorted(hidden))} not seen since put down (its tag is hidden "
                        "now): taken where it was put")
            world = self.perception.ground(tuple(t for t in targets if t not in hidden),
                                           tuple(sorted(required - hidden)), tool)
            if not world.errors:
                world = msgspec.structs.replace(world, objects=tuple(
                    self._as_planned(o, o.id in targets) if o.id in hidden else o for o in world.objects))
        if world.errors:
            raise PortError(world.errors[0])
        self._unseen_moved -= {o.id for o in world.objects if o.source != "tracked"}
        return world

    def _tool(self, i: int, op: str, tool: str, log: StepLog) -> None:
        if self.skills.mounted_tool() == tool:
            return
        self._phase(i, op, "tool_change", tool)
        self.moved = True
        self.skills.change_tool(tool)
        log.tool_changes.append(tool)

    def _plan(self, i: int, op: str, world: WorldState, goal: Goal, tool: str, log: StepLog | None,
              phase: str = "plan", what: str = "", give_up: Callable[[Error], bool] | None = None,
              attempts: int = PLAN_ATTEMPTS) -> PlanReply:
        """Up to ``attempts`` plans (each with a fresh seed), counted in ``log`` when given; raises
        PortError (planning_failed, with the last attempt's message and the object it reached into)
        when none comes, at once after an attempt whose error ``give_up`` accepts."""
        last: PortError | None = None
        for attempt in range(1, attempts + 1):
            self._phase(i, op, phase, f"{what or f'{type(goal).__name__} with {tool}'}, attempt {attempt}")
            self.seed += 1
            t0 = self._clock()
            try:
                plan = self.planner.plan(world, goal, tool, self.skills.joints(), self.seed)
            except PortError as exc:
                last = exc
                if give_up is not None and give_up(exc.error):
                    break
                continue
            finally:
                if log is not None:
                    log.planning_time_s += self._clock() - t0
                    log.plan_attempts += 1
            return plan
        assert last is not None
        raise PortError(Error(code="planning_failed", message=f"no plan after {attempt} attempt{'s' * (attempt > 1)}: "
                              f"{last.error.message}", service=last.error.service or "planner",
                              object_id=last.error.object_id))

    def _execute(self, i: int, op: str, plan: PlanReply, pour: PourSpec | None) -> PourOutcome | None:
        labels = "-".join(s.operator for s in plan.segments)
        self._phase(i, op, "execute", labels)
        self.moved = True
        self._executed += 1
        self._unseen_moved |= {s.holding for s in plan.segments if s.holding and s.holding != STIR_BAR}
        outcome = self.skills.execute(plan, pour)
        self._placed.update({p.object_id: p.pose for p in plan.placed})
        self._park(i, op, tuple(p.object_id for p in plan.placed if p.object_id != STIR_BAR))
        return outcome

    def _park(self, i: int, op: str, released: tuple[str, ...] = ()) -> None:
        """Move the arm to the park configuration, out of the cameras' view of the grid, so that the
        next grounding sees what the arm just put down. The way there is planned on the current
        World State with every object allowed its last validated pose (the arm may hide some);
        an object the run moved and no camera has seen since stands where its plan put it.

        The objects the last plan put down are planned around as targets (no collision margin), as
        that plan saw them: the arm has just let go of them and starts inside the margin perception
        gives other objects (in the dry-run benchmarks 6 of 10 failed workflows failed so). They
        are not asked of perception as targets, which must be seen now: the hand that just let go
        often hides the tag (on the sim 3 of 30 runs of the paper's workflows and 1 of 30 of the
        others stopped so, the fingers still around the beaker a pour had put back).
        Planned up to PLAN_ATTEMPTS times; when no plan comes the arm stays where it is (the
        progress says why) and the run goes on: the park only keeps the cameras' view clear, and
        an object the arm then hides keeps the pose its plan gave it (a required one that no
        camera sees stops the run with its own error). Seen: a park from beside the tool rack
        that every attempt routed through a hanging tool."""
        tool = self.skills.mounted_tool()
        world = self.perception.ground((), (), tool)
        if world.errors:
            raise PortError(world.errors[0])
        objects = tuple(self._as_planned(o, o.id in released) for o in world.objects)
        world = msgspec.structs.replace(world, objects=objects)
        try:
            plan = self._plan(i, op, world, ParkGoal(), tool or "", None, "park", "out of the cameras' view")
        except PortError as exc:
            self._phase(i, op, "park", f"skipped, the arm stays: {exc.error.message}")
            return
        self.skills.execute(plan, None)

    def _as_planned(self, o: ObjectState, released: bool) -> ObjectState:
        """``o`` where the last plan that moved it put it, when no camera has seen it since; with no
        margin, as a target, when the last plan let go of it."""
        if o.id in self._unseen_moved and o.id in self._placed:
            o = msgspec.structs.replace(o, pose=self._placed[o.id])
        return msgspec.structs.replace(o, inflate_m=0.0, is_target=True) if released else o

    def _end(self, status: str, text: str, xdl: str, logs: list[StepLog], steps: tuple[Step, ...],
             error: Error | None, clarification: Clarification | None = None) -> RunReport:
        reports = []
        failed_step = error.step if error is not None and error.step else None
        for log in logs:
            st = "succeeded"
            if log is logs[-1] and status != "succeeded":
                st = "cancelled" if status == "cancelled" else "failed"
            reports.append(log.report(st, error if st == "failed" else None))
        for j in range(len(logs) + 1, len(steps) + 1):
            reports.append(StepReport(index=j, operator=type(steps[j - 1]).__name__, status="not_started"))
        report = RunReport(run_id=self.run_id, text=text, status=status, xdl=xdl, steps=tuple(reports),  # type: ignore[arg-type]
                           failed_step=failed_step, error=error, elapsed_s=round(self._clock() - self._t0, 4),
                           moved=self.moved, summary=self._summary, clarification=clarification)
        said = f"{status}: {self._summary}" if self._summary else status
        if clarification is not None:
            said = f"{status}: {clarification.question}"
        self._progress(RunProgress(run_id=self.run_id, step=failed_step or 0, phase="finish",
                                   elapsed_s=report.elapsed_s, detail=said))
        return report
