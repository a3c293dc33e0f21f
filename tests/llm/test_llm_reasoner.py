"""Action Reasoner: tool choice, blocking geometry against hand-computed distances, target cells."""

from __future__ import annotations

import time

import pytest

from bench.llm_data.reasoner_scenes import reasoner_cases
from models import load_labware
from schemas.llm import Move, PlacedObject, ReasonRequest, Stir, Transfer
from services.llm.reasoner import Reasoner, ReasonError, _Need

R = Reasoner()
LW = load_labware()


@pytest.mark.parametrize(("op", "kind", "tool"), [
    ("Transfer", "beaker", "two_finger"), ("Transfer", "tube", "two_finger"), ("Transfer", "vial", "two_finger"),
    ("Move", "beaker", "three_finger"), ("Move", "flask", "three_finger"), ("Move", "vial", "three_finger"),
    ("Move", "bottle", "suction"), ("Move", "box", "suction"), ("Stir", "flask", "three_finger"),
    ("Stir", "bottle", "three_finger"), ("CleanVessel", "beaker", None),
])
def test_tool_choice_from_geometry(op: str, kind: str, tool: str | None) -> None:
    assert R.tool_for(op, LW.kinds[kind]) == tool


def test_no_tool_for_a_box_pour() -> None:
    with pytest.raises(ReasonError, match="no side grasp for a 0.120 m wide object"):
        R.tool_for("Transfer", LW.kinds["box"])


def test_blocking_distances_hand_computed() -> None:
    # clearance disc of radius 0.1 at (0.5, 0): an obstacle of radius 0.03 blocks iff its centre is within 0.13
    n = _Need((0.5, 0.0), 0.1)
    assert R.blocks(n, (0.5, 0.129), 0.03) and not R.blocks(n, (0.5, 0.131), 0.03)
    # corridor half-width 0.0575 from the base to (0.6, 0): blocks at perpendicular 0.08 < 0.0575 + 0.03 only
    c = _Need((0.6, 0.0), 0.0, corridor_half_m=0.0575)
    assert R.blocks(c, (0.3, 0.08), 0.03) and not R.blocks(c, (0.3, 0.09), 0.03)
    assert not R.blocks(c, (-0.1, 0.0), 0.03)  # behind the base: not on the approach
    # pour circle: rim radius 0.035 + source height 0.085 + obstacle 0.032 = 0.152 > 0.15 cell pitch
    p = _Need((0.45, 0.09), 0.035, pour_m=0.085)
    assert R.blocks(p, (0.30, 0.09), 0.032) and not R.blocks(p, (0.45, -0.09), 0.032)


def test_paper_example_flask_blocks_and_goes_beside_the_stirrer() -> None:
    objs = (PlacedObject(id="beaker_A", kind="beaker", cell="G10"), PlacedObject(id="flask_B", kind="flask", cell="G6"),
            PlacedObject(id="tube_A", kind="tube", cell="G2"))
    r = R.reason(ReasonRequest(current=Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=5.0),
                               next=Stir(vessel="flask_B", time_s=5.0), objects=objs))
    # flask_B at (0.45, 0.09) lies 0.0 m off the base->G10 ray (0.6, 0.09): inside the approach corridor
    assert (r.main_tool, r.rearrange, r.aux_tool) == ("two_finger", True, "three_finger")
    # zone: the stirrer is in G8; G4 and G12 are both 0.15 m from it, G4 comes first
    assert (r.target_cell, r.rearrangements[0].category) == ("G4", "zone")
    # same layout, next procedure does not need the flask: an edge cell far from the work
    r2 = R.reason(ReasonRequest(current=Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=5.0),
                                objects=objs))
    assert r2.rearrangements[0].category == "edge" and r2.target_cell == "G4"


def test_move_onto_an_occupied_cell_clears_it() -> None:
    objs = (PlacedObject(id="box_A", kind="box", cell="G1"), PlacedObject(id="beaker_A", kind="beaker", cell="G11"))
    r = R.reason(ReasonRequest(current=Move(object="box_A", place="G11"), objects=objs))
    assert r.main_tool == "suction" and r.rearrange and r.rearrangements[0].object_id == "beaker_A"
    assert r.target_cell not in ("G5", "G8", "G1", "G11")


def test_agrees_with_sampled_labels_and_is_fast() -> None:
    cases = reasoner_cases(3, 200)
    t0 = time.perf_counter()
    agree = 0
    for c in cases:
        try:
            r = R.reason(c.request)
        except ReasonError:
            agree += not c.placeable  # a refusal is right only where the blockers cannot all be placed
            continue
        assert c.placeable, c.request
        cat = r.rearrangements[0].category if r.rearrangements else None
        agree += (r.main_tool, r.rearrange, r.aux_tool, cat, r.target_cell) == (
            c.main_tool, c.rearrange, c.aux_tool, c.category, c.target_cell)
    ms = (time.perf_counter() - t0) / len(cases) * 1e3
    assert agree >= 0.98 * len(cases)
    assert ms < 5.0


def test_blockers_are_placed_jointly_and_refused_when_they_cannot_all_be() -> None:
    # seed 0 of the benchmark's cases: beaker_B (G11) and box_A (G10) block a Transfer from flask_A in G12;
    # G9 is the only cell box_A may take, so beaker_B goes elsewhere first (it took G9 before, and box_A
    # was refused)
    case = next(c for c in reasoner_cases(0, 600, kinds=("beaker", "flask", "tube", "bottle", "box", "vial"))
                if {o.id: o.cell for o in c.request.objects}.get("box_A") == "G10"
                and {o.id: o.cell for o in c.request.objects}.get("flask_A") == "G12")
    r = R.reason(case.request)
    assert {m.object_id: m.target_cell for m in r.rearrangements}["box_A"] == "G9"
    assert r.target_cell in case.valid_cells and r.rearrangements[0].object_id != "box_A"
    refused = [c for s in range(6) for c in reasoner_cases(s, 600, kinds=("beaker", "flask", "tube", "bottle", "box",
                                                                        "vial")) if not c.placeable]
    assert refused  # the benchmark holds such scenes
    for c in refused:
        with pytest.raises(ReasonError, match="no free, reachable cell to move .* moved too"):
            R.reason(c.request)


def test_blockers_share_out_the_cells_outside_the_work() -> None:
    # a need 0.23 m around G6 covers every cell but G4, G8 and G12 (G5 and G8 are stations): two blockers fit,
    # in different cells; a third is refused, naming the others
    need = [_Need(site=R.layout.grid.centre("G6"), radius_m=0.23)]
    objs = [PlacedObject(id=f"beaker_{x}", kind="beaker", cell=c) for x, c in zip("ABC", ("G1", "G2", "G3"),
                                                                                   strict=True)]
    blockers = [(o, R.radius_m(R.kind(o.kind)), need) for o in objs]
    out = R._assign(blockers[:2], {o.cell for o in objs}, {"G5", "G8"}, need, [], [])
    assert sorted(c for c, _ in out) == ["G12", "G4"]
    with pytest.raises(ReasonError, match=r"no free, reachable cell to move beaker_C to \(with beaker_A, beaker_B "
                                          r"moved too\)"):
        R._assign(blockers, {o.cell for o in objs}, {"G5", "G8"}, need, [], [])


def test_an_object_a_failed_plan_reached_into_is_moved_whatever_the_geometry_says() -> None:
    # beaker_B in G3 is outside every disc of a Transfer G10 -> G2 by the footprint test ...
    objs = (PlacedObject(id="beaker_A", kind="beaker", cell="G10"), PlacedObject(id="tube_A", kind="tube", cell="G2"),
            PlacedObject(id="beaker_B", kind="beaker", cell="G12"))
    step = Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=5.0)
    assert not R.reason(ReasonRequest(current=step, objects=objs)).rearrange
    # ... but a plan of it failed reaching into beaker_B: it is moved, and the reply says why
    r = R.reason(ReasonRequest(current=step, objects=objs, blocking=("beaker_B",)))
    (move,) = r.rearrangements
    assert (move.object_id, move.tool, move.cause) == ("beaker_B", "three_finger", "plan_failure")
    assert "failed reaching into beaker_B" in move.reason
    taken = {o.cell for o in objs} | set(R.station_cell.values())
    assert move.target_cell not in taken
    # the cell it goes to is itself clear of the Transfer's work
    needs, _ = R._needs(step, {o.id: o for o in objs})
    assert not any(R.blocks(n, R.layout.grid.centre(move.target_cell), R.radius_m(LW.kinds["beaker"])) for n in needs)


def test_an_object_the_feasibility_test_names_is_moved_and_the_reply_says_why() -> None:
    objs = (PlacedObject(id="beaker_A", kind="beaker", cell="G10"), PlacedObject(id="tube_A", kind="tube", cell="G2"),
            PlacedObject(id="beaker_B", kind="beaker", cell="G12"))
    step = Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=5.0)
    r = R.reason(ReasonRequest(current=step, objects=objs, blocking=("beaker_B",), blocking_cause="feasibility"))
    (move,) = r.rearrangements
    assert (move.object_id, move.cause) == ("beaker_B", "feasibility")
    assert move.reason == "the planner finds no clear keyframes for Transfer with beaker_B in G12"


def test_a_blocking_name_that_is_unknown_or_the_steps_own_object_is_refused() -> None:
    objs = (PlacedObject(id="beaker_A", kind="beaker", cell="G10"), PlacedObject(id="tube_A", kind="tube", cell="G2"))
    step = Transfer(from_vessel="beaker_A", to_vessel="tube_A", volume_ml=5.0)
    with pytest.raises(ReasonError, match="stirrer is named as blocking but is not in the obstacle layout") as e:
        R.reason(ReasonRequest(current=step, objects=objs, blocking=("stirrer",)))
    assert (e.value.code, e.value.object_id) == ("unknown_object", "stirrer")
    with pytest.raises(ReasonError, match="tube_A is named as blocking, but Transfer handles it"):
        R.reason(ReasonRequest(current=step, objects=objs, blocking=("tube_A",)))
