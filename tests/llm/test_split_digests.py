"""Every split generator gives the samples it always gave: each split, seeds 0-5 (100 samples each), the
reasoner scenes and the LoRA training mixes are regenerated and their sha256 compared with
bench/llm_data/digests.json. The benchmark's figures are comparable across commits only while these hold."""

from __future__ import annotations

import hashlib
import json
import pathlib
from collections.abc import Callable, Sequence

import msgspec
import pytest

from bench.llm_data.blind import blind_pairs
from bench.llm_data.chatty import chatty_pairs
from bench.llm_data.indirect import indirect_pairs
from bench.llm_data.notebook import notebook_pairs
from bench.llm_data.passive import passive_pairs
from bench.llm_data.reasoner_scenes import reasoner_cases
from bench.llm_data.sop import sop_pairs
from bench.llm_data.structures import structures_pairs
from bench.llm_data.templates import xdl_pairs
from training.lora import training_pairs

DIGESTS = json.loads((pathlib.Path(__file__).parents[2] / "bench" / "llm_data" / "digests.json").read_text())
KINDS = ("beaker", "flask", "tube", "bottle", "box", "vial")
# digest key -> the samples of one seed; the keys are the names the digests were first recorded under
SPLITS: dict[str, Callable[[int], Sequence[object]]] = {
    "train": lambda s: xdl_pairs(s, 100, "train"),
    "iid": lambda s: xdl_pairs(s, 100, "iid"),
    "heldout": lambda s: xdl_pairs(s, 100, "heldout"),
    "novel": lambda s: xdl_pairs(s, 100, "novel"),
    "fair": lambda s: indirect_pairs(s, 100),
    "dev2": lambda s: passive_pairs(s, 100),
    "dev3": lambda s: notebook_pairs(s, 100),
    "dev4": lambda s: sop_pairs(s, 100),
    "dev5": lambda s: chatty_pairs(s, 100),
    "dev6": lambda s: structures_pairs(s, 100),
    "blind": lambda s: blind_pairs(s, 100),
    "reasoner": lambda s: reasoner_cases(s, 100, kinds=KINDS),
}


def digest(items: Sequence[object]) -> str:
    return hashlib.sha256(msgspec.json.encode(list(items))).hexdigest()


def test_every_split_and_seed_has_a_recorded_digest() -> None:
    assert set(DIGESTS) == set(SPLITS) | {"training"}
    assert all(set(DIGESTS[k]) == {str(s) for s in range(6)} for k in SPLITS)


@pytest.mark.parametrize("split", sorted(SPLITS))
def test_split_regenerates_byte_identical(split: str) -> None:
    got = {str(s): digest(SPLITS[split](s)) for s in range(6)}
    assert got == DIGESTS[split]


def test_training_mixes_regenerate_byte_identical() -> None:
    assert digest(training_pairs(0, 200, "train")) == DIGESTS["training"]["train"]
    assert digest(training_pairs(0, 200, "dev")) == DIGESTS["training"]["dev"]


def test_a_changed_sample_changes_the_digest() -> None:
    pairs = list(blind_pairs(0, 100))
    pairs[50] = pairs[49]
    assert digest(pairs) != DIGESTS["blind"]["0"]
