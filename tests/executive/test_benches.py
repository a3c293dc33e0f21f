"""bench/rearrangement.py and bench/end_to_end.py: CLI, JSON shape, failure counting and the
rearrangement conditions, with the motion planner replaced by a kinematic stand-in (fast)."""

from __future__ import annotations

import json
import pathlib
import random
import statistics

import msgspec
import numpy as np
import pytest

from bench import end_to_end, rearrangement
from bench.scenes_workflow import OBSTACLE_POOL, blocking_cells, free_cells, overlapping, put
from models import load_labware, load_layout
from schemas.base import Error, Pose
from schemas.llm import ReasonRequest
from schemas.planner import (
    MoveGoal,
    PlacedObject,
    PlanReply,
    PlanRequest,
    PlanStats,
    Segment,
    StirGoal,
    TrajectoryPoint,
    TransferGoal,
)
from services.executive import dryrun
from services.executive.steps import layout_of
from services.planner.feasibility import check as check_feasibility
from services.planner.scenes import START_CONFIGS, labware_object

STIRRER = load_layout().equipment["stirrer"].cell


def stand_in(fail: type | None = None):  # type: ignore[no-untyped-def]
    """A planner that stands every moved object at its goal cell's centre (or fails ``fail`` goals)."""
    def plan(req: PlanRequest, cfg: object = None) -> PlanReply | Error:
        if fail is not None and isinstance(req.goal, fail):
            return Error(code="planning_failed", service="planner", message="stand-in: no particle satisfied ik")
        grid = load_layout().grid
        placed = ()
        goal = req.goal
        if isinstance(goal, MoveGoal | StirGoal):
            oid, cell = (goal.object_id, goal.cell) if isinstance(goal, MoveGoal) else (goal.vessel, STIRRER)
            # standing on the cell's surface: the table, or the top of the equipment there
            o = next(o for o in req.world.objects if o.id == oid)
            top = next((e.size_m[2] for e in load_layout().equipment.values() if e.cell == cell), 0.0)
            half = load_labware().kinds[o.kind].full_height_m / 2
            placed = (PlacedObject(object_id=oid, pose=Pose(position_m=(*grid.centre(cell), top + half))),)
        elif isinstance(goal, TransferGoal):
            src = next(o for o in req.world.objects if o.id == goal.from_vessel)
            placed = (PlacedObject(object_id=src.id, pose=src.pose),)
        q = req.q_start_rad
        return PlanReply(points=(TrajectoryPoint(t_s=0.0, q_rad=q), TrajectoryPoint(t_s=0.5, q_rad=q)),
                         segments=(Segment(operator="MoveFree", start=0, end=1),), placed=placed,
                         stats=PlanStats(attempts=1, planning_time_s=0.0, particles=1, steps=1, satisfied_particles=1,
                                         max_tilt_deg=0.0))
    return plan


def test_rearrangement_cli_writes_every_cell_and_counts_failures(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(dryrun, "plan_motion", stand_in())
    out = tmp_path / "r.json"
    assert rearrangement.main(["--seeds", "0-1", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    trials = doc["trials"]
    for seq in rearrangement.SEQUENCES:
        for cond in rearrangement.CONDITIONS:
            row = doc["summary"][seq][cond]
            assert row["n"] == 2 and row["step1_success_rate"] == 1.0 and row["completion_rate"] == 1.0
            cell = [t for t in trials if t["sequence"] == seq and t["condition"] == cond]
            # the mean of the planning time each trial wrote, where every trial planned and planning
            # took part of its wall time
            assert row["mean_planning_time_s"] == pytest.approx(statistics.fmean(t["planning_time_s"] for t in cell))
            assert all(t["plan_calls"] and 0.0 <= t["planning_time_s"] <= t["wall_s"] for t in cell)
    assert len(trials) == 12 and all(t["status"] == "succeeded" for t in trials)
    none = [t for t in trials if t["condition"] == "none"]
    ctx = [t for t in trials if t["condition"] == "context"]
    assert all(sum(t["rearrangements"]) == 0 for t in none)
    assert sum(sum(t["rearrangements"]) for t in ctx) > 0  # the scenes are congested
    assert "| Transfer -> Stir | context | 2 | 100.0 | 100.0 |" in capsys.readouterr().out

    monkeypatch.setattr(dryrun, "plan_motion", stand_in(fail=TransferGoal))
    assert rearrangement.main(["--seeds", "0-0", "--sequences", "Transfer -> Stir", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    row = doc["summary"]["Transfer -> Stir"]["context"]
    assert (row["n"], row["step1_success_rate"], row["completion_rate"]) == (1, 0.0, 0.0)
    assert all("stand-in" in t["error"] for t in doc["trials"])


def test_random_destinations_clear_the_current_step_and_differ_from_the_reasoners() -> None:
    seq = "Transfer -> Stir"
    steps = rearrangement.SEQUENCES[seq]
    differ = 0
    for seed in range(5):
        world, _ = rearrangement.scene(seq, seed, 4)
        req = ReasonRequest(current=steps[0], next=steps[1], objects=layout_of(world))
        ctx = rearrangement.ConditionLanguage(dryrun.InProcessLanguage(), steps, "context", random.Random(0)).reason(req)
        rnd = rearrangement.ConditionLanguage(dryrun.InProcessLanguage(), steps, "random",
                                              random.Random(seed)).reason(req)
        none = rearrangement.ConditionLanguage(dryrun.InProcessLanguage(), steps, "none", random.Random(0)).reason(req)
        assert ctx.rearrange and none.main_tool == rnd.main_tool == ctx.main_tool and not none.rearrangements
        assert [r.object_id for r in rnd.rearrangements] == [r.object_id for r in ctx.rearrangements]
        assert [r.tool for r in rnd.rearrangements] == [r.tool for r in ctx.rearrangements]
        layout = list(req.objects)
        for r in rnd.rearrangements:
            rest = [o for o in layout if o.id != r.object_id]
            assert r.target_cell in free_cells(()) and r.target_cell not in {o.cell for o in rest}
            assert not blocking_cells(steps[0], rest, r.object_id, [r.target_cell])
            me = next(o for o in layout if o.id == r.object_id)
            layout = [*rest, msgspec.structs.replace(me, cell=r.target_cell, position_m=None)]
        differ += [r.target_cell for r in rnd.rearrangements] != [r.target_cell for r in ctx.rearrangements]
    assert differ >= 1


def test_end_to_end_cli_writes_summary_and_plot(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(dryrun, "plan_motion", stand_in(fail=StirGoal))
    out = tmp_path / "e.json"
    assert end_to_end.main(["--seeds", "0-0", "--backend", "parser", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    s = doc["summary"]
    assert set(s) == {*end_to_end.WORKFLOWS, "overall"}
    for name, row in s.items():
        assert row["n"] == (len(end_to_end.WORKFLOWS) if name == "overall" else 1)
        assert 0.0 <= row["success_rate"] <= row["xdl_success_rate"] <= 1.0
    assert s["Move -> Transfer"]["success_rate"] == 1.0 and s["Transfer -> CleanVessel"]["success_rate"] == 1.0
    assert s["Add -> Stir"]["success_rate"] == 0.0  # every StirGoal fails with the stand-in
    stir = next(t for t in doc["trials"] if t["workflow"] == "Add -> Stir")
    assert stir["xdl_ok"] and not stir["planning_ok"] and stir["failed_step"] == 2 and "stand-in" in stir["error"]
    assert all(t["wall_s"] > 0 for t in doc["trials"])
    assert out.with_suffix(".png").stat().st_size > 1000
    assert "KINEMATIC DRY RUN" in capsys.readouterr().out


def test_end_to_end_sentences_vary_and_name_the_intended_steps() -> None:
    texts = set()
    for seed in range(4):
        world, tool, q, text, steps = end_to_end.trial_setup("Move -> Transfer -> Stir", seed)
        texts.add(text)
        assert [type(s).__name__ for s in steps] == ["Move", "Transfer", "Stir"]
        assert tool in ("two_finger", "three_finger", "suction") and len(q) == 6
        assert steps[0].place in free_cells(world.objects)  # type: ignore[union-attr]
    assert len(texts) == 4


def test_end_to_end_starts_around_park_unless_told_mixed() -> None:
    park = np.asarray(START_CONFIGS["park"])
    home = np.asarray(START_CONFIGS["home"])
    bases = {"park": 0, "home": 0}
    for seed in range(8):
        w_park, _, q_park, _, _ = end_to_end.trial_setup("Move -> Transfer", seed)
        w_mixed, _, q_mixed, _, _ = end_to_end.trial_setup("Move -> Transfer", seed, "mixed")
        assert np.abs(np.asarray(q_park) - park).max() <= 0.15 + 1e-9
        near_home = np.abs(np.asarray(q_mixed) - home).max() <= 0.15 + 1e-9
        bases["home" if near_home else "park"] += 1
        assert w_park.objects == w_mixed.objects  # the scene does not depend on the start
    assert bases["home"] > 0 and bases["park"] > 0


def test_a_run_split_over_processes_merges_into_one_summary(tmp_path: pathlib.Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(dryrun, "plan_motion", stand_in(fail=StirGoal))
    flows = ["--workflows", "Move -> Transfer,Add -> Stir", "--backend", "parser"]
    parts = [tmp_path / "a.json", tmp_path / "b.json"]
    for seeds, part in zip(("0-0", "1-1"), parts, strict=True):
        assert end_to_end.main(["--seeds", seeds, *flows, "--out", str(part)]) == 0
    out = tmp_path / "all.json"
    assert end_to_end.main(["--merge", *map(str, parts), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [t["seed"] for t in doc["trials"]] == [0, 0, 1, 1]
    assert doc["summary"]["overall"]["n"] == 4 and doc["summary"]["Add -> Stir"]["success_rate"] == 0.0
    assert [c["seeds"] for c in doc["config"]["merged_from"]] == ["0-0", "1-1"]
    with pytest.raises(ValueError, match="no trials"):
        (tmp_path / "empty.json").write_text('{"trials": []}')
        end_to_end.main(["--merge", str(tmp_path / "empty.json"), "--out", str(out)])


def test_no_benchmark_scene_holds_objects_inside_each_other_or_the_equipment() -> None:
    # four of the Table 7 scenes of seeds 0-29 once stood a box 4-13 mm inside the scale or the stirrer
    for seq in rearrangement.SEQUENCES:
        for seed in range(30):
            world, _ = rearrangement.scene(seq, seed, 4)
            for o in world.objects:
                others = [x for x in world.objects if x.id != o.id]
                assert not overlapping(o, others), (seq, seed, o.id, overlapping(o, others))
    for wf in end_to_end.WORKFLOWS:
        for seed in range(5):
            world = end_to_end.trial_setup(wf, seed)[0]
            for o in world.objects:
                assert not overlapping(o, [x for x in world.objects if x.id != o.id]), (wf, seed, o.id)


def test_blocked_scenes_set_an_obstacle_where_each_sequence_must_put_a_vessel_down() -> None:
    equipment = load_layout().equipment
    for seq, stations in rearrangement.ON_EQUIPMENT.items():
        for seed in range(10):
            world, _ = rearrangement.scene(seq, seed, 4)
            cells = {o.id: o.cell for o in world.objects}
            on = {c: oid for oid, c in cells.items()}
            assert cells["flask_B"] != equipment["scale"].cell  # the Transfer must carry it onto the scale
            for st in ("scale", "stirrer"):
                obstacle = on.get(equipment[st].cell)
                assert (obstacle is not None) == (st in stations), (seq, seed, st)
                assert obstacle is None or obstacle in OBSTACLE_POOL
            old, _ = rearrangement.scene(seq, seed, 4, "congested")  # flask_B on the scale, nothing else on equipment
            assert {o.cell: o.id for o in old.objects}.get(equipment["scale"].cell) == "flask_B"
            assert equipment["stirrer"].cell not in {o.cell for o in old.objects}
    with pytest.raises(KeyError, match="unknown scene kind 'crowded'; kinds: blocked, congested"):
        rearrangement.scene("Transfer -> Stir", 0, 4, "crowded")


def test_the_planner_finds_no_way_to_put_a_vessel_down_on_a_blocked_station() -> None:
    # the real feasibility test: the carry onto the scale and the Stir's place onto the stirrer have
    # no clear draw while the obstacle stands there, and it names that obstacle
    # (seed 0 of Transfer -> Stir once set a tube on the scale, beside which flask_B fits)
    equipment = load_layout().equipment
    start = START_CONFIGS["park"]
    goals = {"scale": MoveGoal(object_id="flask_B", cell=equipment["scale"].cell),
             "stirrer": StirGoal(vessel="flask_B", stir_bar="stir_bar")}
    for seq, stations in rearrangement.ON_EQUIPMENT.items():
        for seed in range(2):
            world, _ = rearrangement.scene(seq, seed, 4)
            on = {o.cell: o.id for o in world.objects}
            for station in stations:
                rep = check_feasibility(PlanRequest(world=world, goal=goals[station], tool="three_finger",
                                                    q_start_rad=start))
                assert not isinstance(rep, Error)
                place = next(b for b in rep.blocks if b.operator == "place")
                assert (place.object_id, place.clear, place.freed_by) == (
                    "flask_B", 0, (on[equipment[station].cell],)), (seq, seed, station)


def test_a_draw_that_would_reach_into_the_scale_is_drawn_again() -> None:
    grid = load_layout().grid
    x, y = grid.centre("G1")  # beside the scale in G5
    box = labware_object("box_A", x + 0.045, y, 0.3, False)  # turned, its corner inside the scale
    assert overlapping(box, []) == ["scale"]
    beaker = put(random.Random(3), "beaker_C", "G1", among=[labware_object("box_B", x, y + 0.1, 0.0, False)])
    assert beaker.cell == "G1" and not overlapping(beaker, [])
    with pytest.raises(ValueError, match="box_A fits nowhere in G1"):
        put(random.Random(0), "box_A", "G1", among=[labware_object("box_B", x, y, 0.0, False)])
