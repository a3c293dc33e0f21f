"""bench/end_to_end_sim.py's ground-truth checks: each step's check passes on what the step should
leave and names what is wrong otherwise."""

from __future__ import annotations

from dataclasses import dataclass, field

from bench.end_to_end_sim import Snapshot, check_step
from schemas.base import Header
from schemas.llm import CleanVessel, InventoryItem, Move, Stir, Transfer
from schemas.sim import Manifest, VesselContent, VesselContents
from services.skills.lab_stepped import Watch


def contents(**mass_g: float) -> VesselContents:
    return VesselContents(header=Header(), spilled_ml=0.0, total_liquid_mass_g=sum(mass_g.values()), vessels=tuple(
        VesselContent(object_id=v, volume_ml=m, mass_g=m, parts_ml={"water": m}, viscosity_cp=1.0, temp_c=20.0,
                      stir_bar_inside=False, spilled_ml=0.0) for v, m in mass_g.items()))


@dataclass
class FakeSim:
    def manifest(self) -> Manifest:
        return Manifest(header=Header(), seed=None, items=(InventoryItem(id="beaker_A", kind="beaker", volume_ml=50.0,
                                                                        reagent="water"),))


@dataclass
class FakeLab:
    watch: Watch = field(default_factory=Watch)
    sim: FakeSim = field(default_factory=FakeSim)


def test_each_check_passes_on_what_its_step_leaves_and_names_what_is_wrong() -> None:
    lab = FakeLab()
    before = Snapshot({"bottle_A": "G1"}, contents(beaker_A=50.0, flask_B=20.0))
    moved = Snapshot({"bottle_A": "G4"}, contents(beaker_A=40.0, flask_B=29.9))
    assert check_step(Move(object="bottle_A", place="G4"), before, moved, lab) == ""  # type: ignore[arg-type]
    assert "stands in G1" in check_step(Move(object="bottle_A", place="G4"), before, before, lab)  # type: ignore[arg-type]
    ten = Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=10.0)
    assert check_step(ten, before, moved, lab) == ""  # type: ignore[arg-type]  # 9.90 g of 9.97 g: within 0.2 g
    short = Snapshot({}, contents(beaker_A=40.0, flask_B=29.5))
    assert "gained 9.50 g" in check_step(ten, before, short, lab)  # type: ignore[arg-type]
    stir = Stir(vessel="flask_B", time_s=10.0)
    assert "stirred 0.0 s of 10 s" in check_step(stir, before, moved, lab)  # type: ignore[arg-type]
    lab.watch.stirred_s["flask_B"] = 9.6
    assert check_step(stir, before, moved, lab) == ""  # type: ignore[arg-type]
    assert "still holds 40.00 mL" in check_step(CleanVessel(vessel="beaker_A"), before, moved, lab)  # type: ignore[arg-type]
