"""Algorithm 1, driven through fakes: order of phases, tools, rearrangement, retries, halts, cancel."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import pytest

from schemas.base import Error
from schemas.executive import RunProgress
from schemas.llm import InventoryItem, Move, ReasonReply, ReasonRequest, Stir, Transfer, ValidationIssue
from schemas.perception import WorldState
from schemas.planner import BlockFeasibility, FeasibilityReply, Goal, MoveGoal, PlanReply, TransferGoal
from services.executive.ports import Joints, PortError
from services.executive.steps import goal_for, refuse_fixed, station_cell
from services.executive.workflow import CELLS_PER_MOVE, PLAN_ATTEMPTS, REPLAN_ROUNDS, Workflow
from tests.executive.fakes import FakeLab, FakeLanguage, FakePerception, FakePlanner, FakeSkills, rearrange

CELLS = {"bottle_A": "G2", "beaker_A": "G6", "flask_B": "G7", "box_A": "G3", "flask_C": "G5"}
INVENTORY = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=50.0, reagent="ethanol"),
             InventoryItem(id="flask_B", kind="flask"), InventoryItem(id="bottle_A", kind="bottle"))
SENTENCE = (Move(object="bottle_A", place="G4"), Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=10.0),
            Stir(vessel="flask_B", time_s=10.0))


# the reasoner's decision for a Transfer: box_A goes to G12 first, with the suction tool
BOX_A_FIRST = ReasonReply(main_tool="two_finger", rearrange=True, aux_tool="suction", target_cell="G12",
                          rearrangements=(rearrange("box_A", "suction", "G12"),))


def make(steps, **kw):  # type: ignore[no-untyped-def]
    events: list[RunProgress] = []
    parts = dict(language=FakeLanguage(steps, **kw.pop("language", {})), perception=FakePerception(dict(CELLS)),
                 planner=FakePlanner(), skills=FakeSkills(), lab=FakeLab(INVENTORY))
    parts.update(kw)
    wf = Workflow("run1", progress=events.append, **parts)  # type: ignore[arg-type]
    return wf, parts, events


def test_three_step_sentence_follows_algorithm_1() -> None:
    wf, p, events = make(SENTENCE)
    report = wf.run("move the bottle to G4, then transfer 10 mL from beaker_A to flask_B, then stir it for 10 s")
    assert report.status == "succeeded" and report.failed_step is None and report.moved
    park = "execute MoveFree"  # after every executed plan the arm parks out of the cameras' view
    assert p["skills"].calls == [
        "tool three_finger", "execute MoveFree-Pick-MoveHolding-Place", park,
        "execute MoveFree-Pick-MoveHolding-Place", park,  # flask_B onto the scale, still with the 3-finger
        "tool two_finger", "execute MoveFree-SidePick-MoveHolding-Pour-MoveHolding-Place", park,
        "tool three_finger", "execute MoveFree-Pick-MoveHolding-Place", park, "stir flask_B 250 10"]
    assert p["planner"].goals == [("MoveGoal", "three_finger"), ("ParkGoal", "three_finger"),
                                  ("MoveGoal", "three_finger"), ("ParkGoal", "three_finger"),
                                  ("TransferGoal", "two_finger"), ("ParkGoal", "two_finger"),
                                  ("StirGoal", "three_finger"), ("ParkGoal", "three_finger")]
    assert p["language"].calls == ["generate", "validate", "reason Move", "reason Transfer", "reason Stir"]
    # ground before reasoning and again before planning, for every step, and before each park with no
    # targets: the hand that just let go may hide what it put down
    assert p["perception"].calls == ([("bottle_A",)] * 2 + [()] + [("beaker_A", "flask_B"), ("flask_B",), (),
                                     ("beaker_A", "flask_B"), ()] + [("flask_B",)] * 2 + [()])
    phases = [(e.step, e.phase) for e in events]
    assert phases[:2] == [(0, "generate"), (0, "validate")] and phases[-1] == (0, "finish")
    assert phases[2:10] == [(1, "ground"), (1, "reason"), (1, "feasibility"), (1, "tool_change"), (1, "ground"),
                            (1, "feasibility"), (1, "plan"), (1, "execute")]
    # each procedure's first plan is checked for feasibility before anything of it moves (the carry
    # of flask_B onto the scale for the Transfer), with the plan's tool, and every plan but the parks
    # before it is planned: a reply is asked once while nothing has been executed since
    assert p["planner"].checks == [("MoveGoal", "three_finger"), ("MoveGoal", "three_finger"),
                                   ("TransferGoal", "two_finger"), ("StirGoal", "three_finger")]
    transfer = report.steps[1]
    assert transfer.pour is not None and transfer.pour.target_g == pytest.approx(10.0 * 0.789)
    spec = p["skills"].pours[0]
    assert (spec.reagent, spec.source, spec.source_volume_ml, spec.target) == ("ethanol", "beaker_A", 50.0, "flask_B")
    assert transfer.tool_changes == ("two_finger",) and transfer.plan_attempts == 2  # the scale move, the pour
    assert [s.status for s in report.steps] == ["succeeded"] * 3
    assert p["lab"].applied == ["Move", "Transfer", "Stir"]
    assert all(b.elapsed_s >= a.elapsed_s for a, b in zip(events, events[1:], strict=False))


def test_rearrangement_uses_the_auxiliary_tool_first() -> None:
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    language={"decisions": {"Transfer": BOX_A_FIRST}})
    report = wf.run("transfer 10 mL from beaker_A to flask_C")  # flask_C stands on the scale (G5)
    assert report.status == "succeeded"
    assert p["skills"].calls[:4] == ["tool suction", "execute MoveFree-Pick-MoveHolding-Place", "execute MoveFree",
                                     "tool two_finger"]
    assert p["planner"].goals == [("MoveGoal", "suction"), ("ParkGoal", "suction"), ("TransferGoal", "two_finger"),
                                  ("ParkGoal", "two_finger")]
    assert report.steps[0].rearrangements[0].target_cell == "G12"
    assert report.steps[0].tool_changes == ("suction", "two_finger")
    assert ("box_A",) in p["perception"].calls  # grounded before the rearrangement


def test_an_invalid_protocol_stops_before_anything_moves() -> None:
    issue = ValidationIssue(layer="feasibility", code="empty_vessel", step=2, operator="Stir", object_id="beaker_C",
                            message="step 2 (Stir): cannot stir empty vessel beaker_C")
    wf, p, _ = make(SENTENCE, language={"issues": (issue,)})
    report = wf.run("...")
    assert report.status == "failed" and not report.moved and p["skills"].calls == []
    assert report.failed_step == 2 and report.error is not None
    assert report.error.message == "step 2 (Stir): cannot stir empty vessel beaker_C"
    assert report.error.object_id == "beaker_C" and report.error.code == "infeasible"
    assert [s.status for s in report.steps] == ["not_started"] * 3


def test_planning_is_retried_then_fails_with_the_planners_diagnostic() -> None:
    onto_scale = (Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),)
    wf, p, _ = make(onto_scale, planner=FakePlanner(fail_first=PLAN_ATTEMPTS - 1))
    assert wf.run("x").steps[0].plan_attempts == PLAN_ATTEMPTS
    wf, p, _ = make(SENTENCE, planner=FakePlanner(fail_first=99))
    report = wf.run("x")
    assert report.status == "failed" and report.failed_step == 1
    assert report.error is not None and report.error.code == "planning_failed"
    assert report.error.message.startswith("step 1 (Move): no plan after 3 attempts: no particle satisfied upright")
    assert [s.status for s in report.steps] == ["failed", "not_started", "not_started"]
    assert report.steps[0].plan_attempts == 3


def test_a_plan_that_fails_into_a_neighbour_moves_it_and_plans_again() -> None:
    # the Transfer's plans reach into box_A, which the footprint test did not flag: the first failure
    # names it, the reasoner finds it a cell, it is moved, and the Transfer is planned again
    wf, p, events = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                         planner=FakePlanner(blocked_by=["box_A"]))
    report = wf.run("transfer 10 mL from beaker_A to flask_C")
    assert report.status == "succeeded", report.error
    assert p["language"].calls == ["generate", "validate", "reason Transfer", "reason Transfer blocking box_A"]
    assert p["planner"].goals == [("TransferGoal", "two_finger"),  # fails into box_A: no retry of the same goal
                                  ("MoveGoal", "suction"), ("ParkGoal", "suction"),
                                  ("TransferGoal", "two_finger"), ("ParkGoal", "two_finger")]
    assert p["skills"].calls[:3] == ["tool two_finger", "tool suction", "execute MoveFree-Pick-MoveHolding-Place"]
    (moved,) = report.steps[0].rearrangements
    assert (moved.object_id, moved.target_cell, moved.cause) == ("box_A", "G12", "plan_failure")
    assert report.steps[0].plan_attempts == 3  # the failed Transfer, the move of box_A, the Transfer
    said = [e.detail for e in events if e.phase in ("reason", "rearrange")]
    assert any("reached into box_A" in d and "round 1 of" in d for d in said)
    assert any(d.startswith("box_A -> G12 (edge): Transfer is blocked by box_A") for d in said)


def test_a_grasp_that_needs_a_neighbour_moved_first_has_it_moved_before_the_plan() -> None:
    # the feasibility test finds no clear Pick of beaker_A while bottle_A stands where it is (and some
    # without it): bottle_A is found a cell and moved before the Transfer is planned at all
    wf, p, events = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                         planner=FakePlanner(infeasible_with=["bottle_A"]))
    report = wf.run("transfer 10 mL from beaker_A to flask_C")
    assert report.status == "succeeded", report.error
    assert p["language"].calls == ["generate", "validate", "reason Transfer",
                                   "reason Transfer blocking bottle_A (feasibility)"]
    # no Transfer plan was tried before the move: the check came first
    assert p["planner"].goals == [("MoveGoal", "suction"), ("ParkGoal", "suction"),
                                  ("TransferGoal", "two_finger"), ("ParkGoal", "two_finger")]
    assert p["planner"].checks[0] == ("TransferGoal", "two_finger")
    (moved,) = report.steps[0].rearrangements
    assert (moved.object_id, moved.target_cell, moved.cause) == ("bottle_A", "G12", "feasibility")
    said = [e.detail for e in events if e.phase == "feasibility"]
    assert any(d.startswith("pick of beaker_A: none of 128 draws has clear keyframes with bottle_A") for d in said)


def test_a_planner_without_the_feasibility_test_still_plans_the_step() -> None:
    wf, p, events = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                         planner=FakePlanner(feasibility_down=True))
    report = wf.run("x")
    assert report.status == "succeeded", report.error
    assert ("TransferGoal", "two_finger") in p["planner"].goals
    assert any(e.phase == "feasibility" and e.detail.startswith("not checked: no planner answers") for e in events)


def test_a_step_blocked_by_fixed_equipment_is_refused_naming_it_before_anything_moves() -> None:
    wf, p, events = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                         language={"decisions": {"Transfer": BOX_A_FIRST}}, planner=FakePlanner(fixed_block="stirrer"))
    report = wf.run("transfer 10 mL from beaker_A to flask_C")  # flask_C stands on the scale (G5)
    assert report.status == "failed" and report.failed_step == 1 and report.error is not None
    assert (report.error.code, report.error.object_id, report.error.step) == ("infeasible", "stirrer", 1)
    assert report.error.message == ("step 1 (Transfer): Transfer is refused: the pick of beaker_A has no clear "
                                    "keyframes in 2048 draws with stirrer where it stands, and fixed equipment is "
                                    "never moved")
    # refused on the test alone: no tool change, no rearrangement (the reasoner asked for box_A's), no plan
    assert not report.moved and p["skills"].calls == [] and p["planner"].goals == []
    assert p["planner"].checks == [("TransferGoal", "two_finger")]
    assert report.steps[0].rearrangements == () and report.steps[0].status == "failed"


def test_a_later_step_blocked_by_a_rack_tool_is_refused_after_the_steps_before_it() -> None:
    # the Stir's first plan is refused; the Move and the Transfer before it ran
    wf, p, _ = make(SENTENCE, planner=FakePlanner(fixed_block="three_finger@rack", fixed_goals=("StirGoal",)))
    report = wf.run("x")
    assert report.status == "failed" and report.failed_step == 3 and report.error is not None
    assert (report.error.code, report.error.object_id) == ("infeasible", "three_finger@rack")
    assert "with the three_finger tool hanging in the rack where it stands" in report.error.message
    assert [s.status for s in report.steps] == ["succeeded", "succeeded", "failed"]
    assert ("StirGoal", "three_finger") not in p["planner"].goals


def test_a_block_a_neighbour_frees_is_not_refused_for_equipment() -> None:
    # a neighbour that would free the block is moved, never blamed on the equipment beside it
    fixed = FeasibilityReply(blocks=(BlockFeasibility(operator="pick", object_id="beaker_A", clear=0, drawn=512,
                                                      freed_by=("bottle_A",), fixed_by=("stirrer",)),))
    refuse_fixed(fixed, "Transfer")  # no raise
    clear = FeasibilityReply(blocks=(BlockFeasibility(operator="pick", object_id="beaker_A", clear=3, drawn=128,
                                                      fixed_by=("stirrer",)),))
    refuse_fixed(clear, "Transfer")
    with pytest.raises(PortError) as e:
        refuse_fixed(FeasibilityReply(blocks=(BlockFeasibility(operator="place", object_id="flask_B", clear=0,
                                                               drawn=2048, fixed_by=("scale", "stirrer")),)), "Stir")
    assert e.value.error.object_id == "scale" and "with scale, stirrer where they stand" in e.value.error.message


def test_what_stands_on_the_scale_is_moved_off_before_the_receiving_vessel_is_carried_there() -> None:
    # flask_B stands in G7; the feasibility test of its carry onto the scale names box_A
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=10.0),),
                    planner=FakePlanner(infeasible_with=["box_A"]))
    report = wf.run("x")
    assert report.status == "succeeded", report.error
    # found a cell as for the Transfer (clear of its pour), then the carry, then the pour
    assert p["language"].calls[-1] == "reason Transfer blocking box_A (feasibility)"
    assert [g for g in p["planner"].goals if g[0] != "ParkGoal"] == [
        ("MoveGoal", "suction"), ("MoveGoal", "three_finger"), ("TransferGoal", "two_finger")]
    (moved,) = report.steps[0].rearrangements
    assert (moved.object_id, moved.cause) == ("box_A", "feasibility")


def test_a_plan_whose_blocker_the_reasoner_leaves_in_place_is_not_planned_again() -> None:
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    language={"declines": True}, planner=FakePlanner(blocked_by=["bottle_A"]))
    report = wf.run("x")
    assert report.status == "failed" and report.error is not None and report.error.object_id == "bottle_A"
    assert report.error.message.endswith("; the reasoner moved nothing, so bottle_A stays in the way")
    assert p["planner"].goals.count(("TransferGoal", "two_finger")) == 1
    assert "reason Transfer blocking bottle_A" in p["language"].calls


def test_the_feasibility_test_never_moves_the_procedures_own_objects() -> None:
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    planner=FakePlanner(infeasible_with=["flask_C"]))
    report = wf.run("x")
    assert report.status == "succeeded", report.error  # the plan is left to find out
    assert not any("blocking" in c for c in p["language"].calls)
    assert report.steps[0].rearrangements == ()


def test_a_rearrangement_whose_plan_fails_into_another_object_moves_that_one_first() -> None:
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    language={"decisions": {"Transfer": BOX_A_FIRST}}, planner=FakePlanner(blocked_by=["bottle_A"]))
    report = wf.run("x")
    assert report.status == "succeeded", report.error
    # the move of box_A reached into bottle_A: bottle_A goes first, then box_A, then the Transfer
    assert "reason Move blocking bottle_A" in p["language"].calls
    assert [r.object_id for r in report.steps[0].rearrangements] == ["bottle_A", "box_A"]
    assert [r.cause for r in report.steps[0].rearrangements] == ["plan_failure", "geometry"]


def test_a_failed_plan_never_moves_the_procedures_own_objects_out_of_the_way() -> None:
    # the move of box_A (a rearrangement for the Transfer) reaches into beaker_A, the Transfer's source:
    # beaker_A is not shuffled away; box_A is tried in other cells, and then the failure stands
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    language={"decisions": {"Transfer": BOX_A_FIRST}}, planner=FakePlanner(blocked_by=["beaker_A"]))
    report = wf.run("x")
    assert report.status == "failed" and report.error is not None and report.error.object_id == "beaker_A"
    assert not any("blocking beaker_A" in c for c in p["language"].calls)
    assert p["language"].calls.count("reason Transfer blocking box_A") == CELLS_PER_MOVE - 1
    assert p["planner"].goals.count(("MoveGoal", "suction")) == CELLS_PER_MOVE  # one attempt a cell
    assert report.steps[0].rearrangements == ()


def test_a_rearrangement_no_plan_puts_in_its_cell_goes_to_another() -> None:
    # the plan of box_A's Move to G12 fails (not into an object): the reasoner finds it another cell,
    # G12 marked unavailable, and the Transfer goes on
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    language={"decisions": {"Transfer": BOX_A_FIRST}}, planner=FakePlanner(fail_first=1))
    asked: list[tuple[str, ...]] = []
    decide = p["language"].reason

    def reason(request: ReasonRequest) -> ReasonReply:
        if request.blocking:
            asked.append(request.unavailable_cells)
            return ReasonReply(main_tool="two_finger", rearrange=True, aux_tool="suction", target_cell="G9",
                               rearrangements=(rearrange("box_A", "suction", "G9"),))
        return decide(request)

    p["language"].reason = reason
    report = wf.run("x")
    assert report.status == "succeeded", report.error
    assert asked == [("G12",)]
    (moved,) = report.steps[0].rearrangements
    assert moved.target_cell == "G9" and moved.reason.endswith("; no plan put it in G12")


def test_replanning_is_bounded_in_rounds() -> None:
    blockers = ["box_A", "bottle_A", "flask_B"]
    assert len(blockers) > REPLAN_ROUNDS
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    planner=FakePlanner(blocked_by=list(blockers)))
    report = wf.run("x")
    assert report.status == "failed" and report.error is not None
    assert [r.object_id for r in report.steps[0].rearrangements] == blockers[:REPLAN_ROUNDS]
    assert report.error.object_id == blockers[REPLAN_ROUNDS] and report.error.code == "planning_failed"
    # the last round is retried as a plain failure, with fresh seeds
    assert report.error.message.startswith(f"step 1 (Transfer): no plan after {PLAN_ATTEMPTS} attempts")


def test_a_step_blocked_by_fixed_equipment_is_refused_naming_it() -> None:
    wf, p, _ = make((Move(object="bottle_A", place="G4"),), planner=FakePlanner(blocked_by=["stirrer"]),
                    perception=FakePerception(dict(CELLS), equipment=("stirrer", "scale")))
    report = wf.run("move bottle_A to G4")
    assert report.status == "failed" and report.error is not None
    assert report.error.object_id == "stirrer" and report.error.code == "planning_failed"
    assert report.error.message.endswith("stirrer is fixed equipment, which is never moved")
    assert report.steps[0].rearrangements == () and p["language"].calls == ["generate", "validate", "reason Move"]
    assert report.steps[0].plan_attempts == PLAN_ATTEMPTS


def test_an_object_neither_camera_sees_halts_the_step_and_names_it() -> None:
    wf, p, _ = make(SENTENCE, perception=FakePerception(dict(CELLS), unseen={"flask_B"}))
    report = wf.run("x")
    assert report.failed_step == 2 and report.error is not None and report.error.object_id == "flask_B"
    assert "flask_B is not seen" in report.error.message
    assert not any("two_finger" in c for c in p["skills"].calls)


def test_cancel_stops_the_arm_and_reports_cancelled() -> None:
    cancel = threading.Event()
    skills = FakeSkills(on_execute=cancel.set)
    wf, p, _ = make(SENTENCE, skills=skills, cancel=cancel)
    report = wf.run("x")
    assert report.status == "cancelled" and skills.calls[-1] == "stop"
    # the move in flight finished (the fake cannot stop it); the next phase, step 1's park, saw the cancel
    assert skills.calls[:2] == ["tool three_finger", "execute MoveFree-Pick-MoveHolding-Place"]
    assert [s.status for s in report.steps] == ["cancelled", "not_started", "not_started"]


def test_a_failed_skill_names_the_step() -> None:
    wf, p, _ = make(SENTENCE, skills=FakeSkills(fail_on="stir"))
    report = wf.run("x")
    assert report.failed_step == 3 and report.error is not None and report.error.service == "skills"
    assert report.error.message.startswith("step 3 (Stir): stir flask_B")


def test_goals_and_stations() -> None:
    assert station_cell("stirrer") == "G8" and station_cell("scale") == "G5" and station_cell("G4") == "G4"
    _, p, _ = make(())
    world = p["perception"].ground((), (), None)
    from schemas.llm import CleanVessel, HeatChill

    assert goal_for(CleanVessel(vessel="flask_B"), world) is None
    heat = goal_for(HeatChill(vessel="flask_B", temp_c=60, time_s=30), world)
    assert heat is not None and getattr(heat, "cell", None) == "G8"


def test_an_object_the_run_moved_must_be_seen_again() -> None:
    wf, p, _ = make(SENTENCE)
    assert wf.run("x").status == "succeeded"
    # bottle_A was carried in step 1: the first boundary of step 2 requires it, the fake saw it, so no later one does
    # (groundings 0-2 are step 1's two and its park's; the parks require nothing)
    req = p["perception"].required
    assert "bottle_A" not in req[2] and "bottle_A" in req[3] and all("bottle_A" not in r for r in req[4:])


def test_an_object_the_run_put_down_and_no_camera_sees_is_planned_around_where_it_was_put() -> None:
    perception = FakePerception(dict(CELLS))
    skills = FakeSkills(on_execute=lambda: perception.unseen.add("bottle_A"))  # hidden once the Move is done
    wf, p, events = make(SENTENCE, perception=perception, skills=skills)
    report = wf.run("x")
    assert report.status == "succeeded"  # no later step touches bottle_A
    names = [g for g, _ in p["planner"].goals]
    assert names[:2] == ["MoveGoal", "ParkGoal"]
    park_world = p["planner"].worlds[1]
    bottle = next(o for o in park_world.objects if o.id == "bottle_A")
    assert bottle.pose.position_m == (0.3, -0.27, 0.07)  # the Move's planned placement, not a stale pose
    assert bottle.is_target and bottle.inflate_m == 0.0  # just let go of: no margin, as the Move's plan saw it
    assert p["perception"].calls[2] == ()  # the park asked for no fresh view of what the hand may hide
    # every later plan sees it where the Move put it, as an obstacle with its margin
    for w in p["planner"].worlds[2:]:
        b = next(o for o in w.objects if o.id == "bottle_A")
        assert b.pose.position_m == (0.3, -0.27, 0.07) and not b.is_target and b.inflate_m == 0.01
    # it stayed required (each boundary asked for it first), and the progress said what stood in
    req = perception.required
    calls = perception.calls
    retries = [k for k in range(len(req) - 1) if calls[k] == calls[k + 1] and "bottle_A" in req[k]
               and set(req[k + 1]) == set(req[k]) - {"bottle_A"}]
    assert len(retries) == 5  # the five groundings of steps 2 and 3 (the parks require nothing)
    notes = [e for e in events if e.phase == "ground" and "bottle_A not seen since put down" in e.detail]
    assert notes and notes[0].step == 2


def test_a_hidden_object_the_run_put_down_is_taken_where_it_was_put_even_by_the_step_that_uses_it() -> None:
    perception = FakePerception(dict(CELLS))
    n_exec: list[str] = []

    def hide_flask_once_carried() -> None:  # flask_B is carried onto the scale in step 2
        n_exec.append("x")
        if len(n_exec) == 3:  # the Move, its park, then the carry onto the scale
            perception.unseen.add("flask_B")

    wf, p, events = make(SENTENCE, perception=perception, skills=FakeSkills(on_execute=hide_flask_once_carried))
    assert wf.run("x").status == "succeeded"
    transfer_world = p["planner"].worlds[p["planner"].goals.index(("TransferGoal", "two_finger"))]
    flask = next(o for o in transfer_world.objects if o.id == "flask_B")
    assert flask.is_target and flask.inflate_m == 0.0 and flask.source == "tracked"  # the pour's target, unseen
    assert flask.pose.position_m == (0.3, -0.27, 0.07)  # where the carry onto the scale put it
    assert any("flask_B not seen since put down" in e.detail for e in events)


def test_a_hidden_object_the_run_never_moved_stops_the_run_by_name() -> None:
    perception = FakePerception(dict(CELLS), unseen={"beaker_A"})
    wf, p, _ = make(SENTENCE, perception=perception)
    report = wf.run("x")
    assert report.status == "failed" and report.failed_step == 2
    assert report.error is not None and report.error.object_id == "beaker_A"
    assert "TransferGoal" not in [g for g, _ in p["planner"].goals]  # stopped before planning the pour


def test_a_park_is_planned_again_when_a_plan_fails_and_skipped_when_none_comes() -> None:
    wf, p, _ = make(SENTENCE, planner=FakePlanner(fail_parks=2))
    assert wf.run("x").status == "succeeded"
    assert p["planner"].goals[:4] == [("MoveGoal", "three_finger")] + [("ParkGoal", "three_finger")] * 3
    assert p["skills"].calls[:3] == ["tool three_finger", "execute MoveFree-Pick-MoveHolding-Place", "execute MoveFree"]
    wf, p, events = make(SENTENCE, planner=FakePlanner(fail_parks=3))
    assert wf.run("x").status == "succeeded"  # the park keeps the view clear; without it the run goes on
    assert p["skills"].calls[:3] == ["tool three_finger", "execute MoveFree-Pick-MoveHolding-Place",
                                     "execute MoveFree-Pick-MoveHolding-Place"]  # no park motion in between
    skipped = [e for e in events if e.phase == "park" and e.detail.startswith("skipped")]
    assert len(skipped) == 1 and skipped[0].step == 1 and "no plan after 3 attempts" in skipped[0].detail


def test_a_pour_far_off_its_target_fails_its_step_and_names_the_vessel() -> None:
    wf, p, _ = make(SENTENCE, skills=FakeSkills(pour_error_g=9.7))
    report = wf.run("x")
    assert report.status == "failed" and report.failed_step == 2 and report.error is not None
    assert report.error.code == "execution_failed" and report.error.object_id == "flask_B"
    assert "tolerance 0.2 g" in report.error.message
    assert report.steps[1].pour is not None and report.steps[1].pour.error_g == 9.7  # the outcome is kept
    assert report.steps[2].status == "not_started"


@dataclass
class InTheWayAgain(FakePlanner):
    """The feasibility test names bottle_A; once it has been moved, the first Transfer plan reaches
    into it where it was put."""

    moves_of_bottle: int = 0
    failed_once: bool = False

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> PlanReply:
        if isinstance(goal, MoveGoal) and goal.object_id == "bottle_A":
            self.moves_of_bottle += 1
        elif isinstance(goal, TransferGoal) and self.moves_of_bottle == 1 and not self.failed_once:
            self.failed_once = True
            self.goals.append(("TransferGoal", tool))
            raise PortError(Error(code="planning_failed", service="planner", object_id="bottle_A",
                                  message="the forearm reaches 1.6 mm into bottle_A during Place of beaker_A"))
        return super().plan(world, goal, tool, q_start, seed)


def test_an_object_the_feasibility_test_had_moved_is_moved_again_when_a_plan_reaches_into_it() -> None:
    wf, p, _ = make((Transfer(from_vessel="beaker_A", to_vessel="flask_C", volume_ml=10.0),),
                    planner=InTheWayAgain(infeasible_with=["bottle_A"]))
    report = wf.run("x")
    assert report.status == "succeeded", report.error
    assert [(r.object_id, r.cause) for r in report.steps[0].rearrangements] == [
        ("bottle_A", "feasibility"), ("bottle_A", "plan_failure")]
    assert p["planner"].goals.count(("TransferGoal", "two_finger")) == 2
