"""Algorithm 1 in-process on the stepped MuJoCo sim (services/executive/simrun.py): a refused
instruction moves nothing, a device-only step changes the sim's ground truth, a Move ends with the
object in its cell."""

from __future__ import annotations

import pathlib
from collections.abc import Iterator

import pytest

from models import load_layout, load_reagents
from services.executive.dryrun import InProcessLanguage
from services.executive.simrun import sim_workflow
from services.skills.lab_stepped import SteppedLab


@pytest.fixture(scope="module")
def language() -> InProcessLanguage:
    return InProcessLanguage()


@pytest.fixture
def lab(tmp_path: pathlib.Path) -> Iterator[SteppedLab]:
    lab = SteppedLab(calibration=tmp_path / "calibration.json")
    yield lab
    lab.close()


def _volume(lab: SteppedLab, vessel: str) -> float:
    return next(c.volume_ml for c in lab.sim.contents().vessels if c.object_id == vessel)


def test_an_unknown_object_stops_the_run_before_anything_moves(lab: SteppedLab, language: InProcessLanguage) -> None:
    t0 = lab.now_s()
    report = sim_workflow("bad", lab, language).run("transfer 5 mL from tube_Z to flask_B")
    assert report.status == "failed" and not report.moved
    assert report.error is not None and "tube_Z" in report.error.message
    assert lab.watch.trajectories == 0 and lab.now_s() == t0


def test_a_device_step_changes_the_ground_truth(lab: SteppedLab, language: InProcessLanguage) -> None:
    assert _volume(lab, "beaker_A") > 0
    report = sim_workflow("clean", lab, language).run("clean beaker_A")
    assert report.status == "succeeded", report.error
    assert _volume(lab, "beaker_A") == 0.0 and lab.watch.trajectories == 0


def test_a_move_ends_with_the_object_in_its_cell(lab: SteppedLab, language: InProcessLanguage) -> None:
    report = sim_workflow("move", lab, language).run("move bottle_A to G4")
    assert report.status == "succeeded", report.error
    p = next(p for p in lab.sim.poses().objects if p.object_id == "bottle_A").T_base_obj.position_m
    assert load_layout().grid.cell_at(p[0], p[1]) == "G4"
    assert report.steps[0].tool_changes and lab.watch.trajectories >= 6  # rack moves, then the move itself
    assert lab.sim.contents().spilled_ml == 0.0


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_the_end_to_end_sentence_in_process(lab: SteppedLab, language: InProcessLanguage) -> None:
    """tests/test_end_to_end.py's sentence and ground-truth checks, without the processes and the bus."""
    from tests.test_end_to_end import SENTENCE

    report = sim_workflow("e2e", lab, language).run(SENTENCE)
    assert report.status == "succeeded", report.error
    p = next(p for p in lab.sim.poses().objects if p.object_id == "bottle_A").T_base_obj.position_m
    assert load_layout().grid.cell_at(p[0], p[1]) == "G4"
    flask = next(c for c in lab.sim.contents().vessels if c.object_id == "flask_B")
    assert abs(flask.mass_g - 10.0 * load_reagents().get("water").density_g_ml) <= 0.2, flask
    assert lab.sim.contents().spilled_ml == 0.0
    assert lab.watch.max_carry_tilt_deg <= 5.0, lab.watch.worst
    assert lab.watch.stirred_s.get("flask_B", 0.0) >= 10.0 - 0.5
