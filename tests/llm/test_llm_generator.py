"""The structured parser backend, the generate/validate loop, the registry and the batch CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bench.llm_data.templates import HELDOUT_LEXICON, NOVEL_LEXICON, TRAIN_LEXICON, xdl_pairs
from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Stir, Transfer
from services.llm.backend import GenerationError
from services.llm.generator import Generator, GeneratorConfig, make_backend
from services.llm.parser import StructuredParser
from services.llm.xdl import parse

INV = tuple(InventoryItem(id=i, kind=i.split("_")[0], volume_ml=v) for i, v in
            [("beaker_A", 50.0), ("beaker_B", 0.0), ("flask_B", 0.0), ("tube_A", 0.0), ("bottle_A", 100.0),
             ("box_A", 0.0)])
P = StructuredParser()


@pytest.mark.parametrize(("text", "steps"), [
    ("move the bottle to the back left corner, pour 12 mL from beaker_A into flask_B, then stir flask_B at "
     "300 rpm for 20 s",
     [Move(object="bottle_A", place="G9"), Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=12.0),
      Stir(vessel="flask_B", time_s=20.0, stir_speed_rpm=300.0)]),
    ("Pour 5 mL from beaker A into flask_B and stir it for half a minute",
     [Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=5.0), Stir(vessel="flask_B", time_s=30.0)]),
    ("Before stirring flask_B for twenty seconds, add 5 ml ethanol to the same flask",
     [Add(vessel="flask_B", reagent="ethanol", volume_ml=5.0), Stir(vessel="flask_B", time_s=20.0)]),
    ("Stir beaker_B for 30 s after adding 3 mL of acetone to it",
     [Add(vessel="beaker_B", reagent="acetone", volume_ml=3.0), Stir(vessel="beaker_B", time_s=30.0)]),
    ("chill tube_A to 4 degrees for a minute and a half",
     [HeatChill(vessel="tube_A", temp_c=4.0, time_s=90.0)]),
    ("Clean beaker_A with ethanol and flask_B",
     [CleanVessel(vessel="beaker_A", solvent="ethanol"), CleanVessel(vessel="flask_B", solvent="ethanol")]),
    ("put the box on cell 4", [Move(object="box_A", place="G4")]),
    ("move 7 mL from the bottle to the flask", [Transfer(from_vessel="bottle_A", to_vessel="flask_B", volume_ml=7.0)]),
])
def test_parser_handles_what_a_chemist_types(text: str, steps: list) -> None:
    assert P.generate(text, INV) == steps


@pytest.mark.parametrize(("text", "code", "message"), [
    ("stir the beaker for 20 s", "invalid_request",
     "'the beaker' is ambiguous: the inventory holds beaker_A, beaker_B; name one"),
    ("stir flask_C for 20 s", "unknown_object",
     "flask_C is not in the inventory (present: beaker_A, beaker_B, flask_B, tube_A, bottle_A, box_A)"),
    ("stir the vial for 2 s", "unknown_object",
     "there is no vial in the inventory (present: beaker_A, beaker_B, flask_B, tube_A, bottle_A, box_A)"),
    ("move box_A to the back corner", "invalid_request",
     "'the back corner' is ambiguous: it could be G9 or G12; say front/back and left/right, or name the cell"),
    ("stir beaker_A", "invalid_request", "'stir beaker_A': Stir needs a time, none is given"),
])
def test_parser_errors_name_the_candidates(text: str, code: str, message: str) -> None:
    with pytest.raises(GenerationError) as e:
        P.generate(text, INV)
    assert (e.value.code, e.value.message) == (code, message)


def test_generator_renders_validates_and_reports_infeasible() -> None:
    gen = Generator()
    ok = gen.generate("add 10 mL of water to beaker_B, then stir it for 20 s", INV)
    assert ok.error is None and ok.protocol is not None and ok.rounds == 1
    assert '<Stir vessel="beaker_B" time="20 s" stir_speed="250 RPM"/>' in ok.protocol.xdl
    assert parse(ok.protocol.xdl) == (list(ok.protocol.steps), [])
    bad = gen.generate("stir beaker_B for 20 s", INV, max_rounds=5)
    assert bad.protocol is None and bad.error is not None
    assert (bad.error.code, bad.error.message, bad.error.step) == (
        "infeasible", "step 1 (Stir): cannot stir empty vessel beaker_B", 1)
    assert bad.rounds == 2  # the deterministic parser repeated itself, so the loop stopped before 5


def test_registry_lists_backends_on_unknown_name() -> None:
    with pytest.raises(ValueError, match=r"unknown backend 'gpt'; backends: hf-lora, minilm, minilm\+smollm2, "
                                         r"minilm\+tagger, openai, parser, smollm2-lora, tagger, tagger\+parser"):
        make_backend("gpt")
    with pytest.raises(ValueError, match="unknown backend"):
        GeneratorConfig(backend="gpt")


def test_heldout_lexicon_is_disjoint_from_training_and_splits_are_seeded() -> None:
    train = {v for vs in TRAIN_LEXICON.values() for pair in vs for v in pair}
    held = {v for vs in HELDOUT_LEXICON.values() for pair in vs for v in pair}
    novel = {v for vs in NOVEL_LEXICON.values() for pair in vs for v in pair}
    assert not train & held and not train & novel and not held & novel
    a, b = xdl_pairs(7, 30, "heldout"), xdl_pairs(7, 30, "heldout")
    assert a == b
    n_steps = [len(p.steps) for p in xdl_pairs(0, 1000, "train")]
    assert abs(n_steps.count(1) / 1000 - 0.3) < 0.05 and abs(n_steps.count(2) / 1000 - 0.4) < 0.05
    assert not any(v in p.text.lower().split() for p in xdl_pairs(0, 300, "train") for v in held)


def test_parser_exact_match_on_seeded_splits() -> None:
    for split in ("iid", "heldout"):
        pairs = xdl_pairs(1, 150, split)
        hits = sum(P.generate(p.text, p.inventory) == list(p.steps) for p in pairs)
        assert hits == len(pairs), split


def test_batch_cli_round_trip() -> None:
    lines = [
        {"text": "add 5 mL water to beaker_A then stir it for 20 s", "inventory": [{"id": "beaker_A", "kind": "beaker"}]},
        {"text": "stir beaker_A for 20 s", "inventory": [{"id": "beaker_A", "kind": "beaker"}]},
    ]
    lines.append({"text": "stir beaker_A for 20 s. " * 200, "inventory": [{"id": "beaker_A", "kind": "beaker"}]})
    stdin = "\n".join(json.dumps(x) for x in lines) + "\nnot json\n"
    out = subprocess.run([sys.executable, "-m", "services.llm", "generate", "--batch"], input=stdin,
                         capture_output=True, text=True, timeout=60, check=True).stdout.splitlines()
    rows = [json.loads(x) for x in out]
    assert len(rows) == 4
    assert '<Add vessel="beaker_A" reagent="water" volume="5 mL"/>' in rows[0]["xdl"]
    assert rows[1] == {"error": "step 1 (Stir): cannot stir empty vessel beaker_A", "code": "infeasible"}
    assert rows[2] == {"error": "line 3: the instruction is 4800 bytes (UTF-8); the most taken is 4096 "
                                "(AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES)", "code": "too_large"}
    assert rows[3]["code"] == "validation" and rows[3]["error"].startswith("line 4: JSON is malformed")


@pytest.mark.parametrize("oid", ["tube_Z", "beaker_E", "flask_1"])
def test_an_id_outside_the_inventory_is_named(oid: str) -> None:
    inv = (InventoryItem(id="flask_B", kind="flask"), InventoryItem(id="tube_A", kind="tube", volume_ml=10.0,
                                                                    reagent="water"))
    with pytest.raises(GenerationError) as exc:
        StructuredParser().generate(f"transfer 5 mL from {oid} to flask_B", inv)
    assert exc.value.code == "unknown_object" and oid in str(exc.value)
