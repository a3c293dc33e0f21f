"""The hand-written instruction split (bench/llm_data/handwritten.jsonl) is well-formed and physically consistent.

Each line is one instruction with its inventory and either the protocol it must become or the reason a
careful assistant asks instead. These tests check the data, not the parser: every line decodes into the
schema's types, ids are unique, every object a step names is on the bench, no vessel is poured from,
stirred or heated while empty, no received volume overfills the vessel (capacities from
models/labware.json) and each style is represented.
"""

from __future__ import annotations

import collections
import json
import pathlib
import re
from typing import Literal

import msgspec
import pytest

from schemas.llm import STATIONS, Add, CleanVessel, HeatChill, InventoryItem, Move, Step, Stir, Transfer

ROOT = pathlib.Path(__file__).resolve().parents[2]
DATA = ROOT / "bench" / "llm_data" / "handwritten.jsonl"
STYLES = frozenset({"terse", "abbrev", "polite", "narrative", "chatty", "negation", "typo", "dictation",
                    "notebook", "decimals", "repeat", "before", "mixed"})
REAGENTS = frozenset({"water", "ethanol", "methanol", "acetone", "brine", "toluene", "hexane", "buffer"})
SOLVENTS = frozenset({"water", "ethanol", "acetone"})
# G5 and G8 hold the scale and the stirrer: a Move there names the station instead
PLACES = frozenset({f"G{n}" for n in range(1, 13)} - {"G5", "G8"} | set(STATIONS))
OBJECT_ID = re.compile(r"^(?P<kind>[a-z]+)_[A-D]$")
MIN_PER_STYLE = 20


class Item(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    id: str
    style: str
    text: str
    inventory: tuple[InventoryItem, ...]
    expect: Literal["protocol", "ask"]
    steps: tuple[Step, ...] = ()
    why: str = ""


def _capacities() -> dict[str, float]:
    kinds = json.loads((ROOT / "models" / "labware.json").read_text(encoding="utf-8"))["kinds"]
    return {name: float(spec["capacity_ml"]) for name, spec in kinds.items()}


CAPACITY = _capacities()


def _load() -> list[Item]:
    decoder = msgspec.json.Decoder(Item)
    lines = DATA.read_text(encoding="utf-8").splitlines()
    return [decoder.decode(line) for line in lines if line.strip()]


ITEMS = _load()


def _named(step: Step) -> list[str]:
    if isinstance(step, Transfer):
        return [step.from_vessel, step.to_vessel]
    if isinstance(step, Move):
        return [step.object]
    return [step.vessel]


def _problems(item: Item) -> list[str]:
    """What is physically wrong with ``item``'s protocol against its inventory (empty when nothing)."""
    kinds = {o.id: o.kind for o in item.inventory}
    volume = {o.id: o.volume_ml for o in item.inventory}
    found = []
    for n, step in enumerate(item.steps, 1):
        missing = [i for i in _named(step) if i not in kinds]
        if missing:
            found.append(f"step {n}: {missing} not in the inventory")
            continue
        if isinstance(step, Add):
            if step.reagent not in REAGENTS:
                found.append(f"step {n}: unknown reagent {step.reagent}")
            volume[step.vessel] += step.volume_ml
        elif isinstance(step, Transfer):
            if step.from_vessel == step.to_vessel:
                found.append(f"step {n}: transfer into itself")
            if volume[step.from_vessel] + 1e-9 < step.volume_ml:
                found.append(f"step {n}: {step.from_vessel} holds {volume[step.from_vessel]} mL, "
                             f"less than {step.volume_ml}")
            volume[step.from_vessel] -= step.volume_ml
            volume[step.to_vessel] += step.volume_ml
        elif isinstance(step, (Stir, HeatChill)):
            if volume[step.vessel] <= 0 or step.time_s <= 0:
                found.append(f"step {n}: {step.vessel} empty or time not positive")
        elif isinstance(step, CleanVessel):
            if step.solvent is not None and step.solvent not in SOLVENTS:
                found.append(f"step {n}: unknown solvent {step.solvent}")
            volume[step.vessel] = 0.0
        elif step.place not in PLACES:
            found.append(f"step {n}: {step.place} is not a place a Move may target")
        for vessel in _named(step):
            if not isinstance(step, Move) and kinds[vessel] == "box":
                found.append(f"step {n}: {vessel} is a box, not a vessel")
            elif volume[vessel] > CAPACITY[kinds[vessel]] + 1e-9:
                found.append(f"step {n}: {vessel} holds {volume[vessel]} mL, over its capacity")
    return found


def test_file_holds_the_promised_amount() -> None:
    counts = collections.Counter(item.expect for item in ITEMS)
    assert len(ITEMS) >= 400
    assert counts["protocol"] >= 300
    assert counts["ask"] >= 60


def test_ids_are_unique_and_numbered() -> None:
    ids = [item.id for item in ITEMS]
    assert len(set(ids)) == len(ids)
    assert all(re.fullmatch(r"hw-[0-9]{4}", i) for i in ids)


def test_each_style_is_known_and_represented() -> None:
    counts = collections.Counter(item.style for item in ITEMS)
    assert set(counts) == STYLES
    assert min(counts.values()) >= MIN_PER_STYLE, counts


@pytest.mark.parametrize("item", ITEMS, ids=[item.id for item in ITEMS])
def test_inventory_is_consistent(item: Item) -> None:
    ids = [o.id for o in item.inventory]
    assert ids and len(set(ids)) == len(ids)
    for obj in item.inventory:
        match = OBJECT_ID.match(obj.id)
        assert match and match["kind"] == obj.kind, obj
        assert obj.kind in CAPACITY, obj
        assert 0 <= obj.volume_ml <= CAPACITY[obj.kind], obj
        assert (obj.volume_ml > 0) == (obj.reagent is not None), obj
        assert obj.reagent is None or obj.reagent in REAGENTS, obj


@pytest.mark.parametrize("item", ITEMS, ids=[item.id for item in ITEMS])
def test_expectation_is_complete(item: Item) -> None:
    assert item.text.strip()
    if item.expect == "ask":
        assert item.why.strip() and not item.steps
    else:
        assert 1 <= len(item.steps) <= 4 and not item.why
        assert _problems(item) == []


def test_the_checks_catch_a_bad_protocol() -> None:
    inventory = (InventoryItem(id="vial_A", kind="vial"), InventoryItem(id="box_A", kind="box"))
    bad = Item(id="hw-9999", style="terse", text="x", inventory=inventory, expect="protocol",
               steps=(Add(vessel="vial_A", reagent="water", volume_ml=9.0), Stir(vessel="flask_B", time_s=1.0),
                      Move(object="box_A", place="G8"), CleanVessel(vessel="box_A")))
    found = _problems(bad)
    assert len(found) == 4, found
