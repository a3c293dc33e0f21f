"""The language module on the hand-written held-out split (bench/llm_data/handwritten.jsonl).

    python bench/llm_handwritten.py --backends minilm,parser --out out/bench_llm_handwritten.json

403 instructions written from the schema alone, without reading the parser, in 13 styles (see
bench/llm_data/handwritten.md). 336 have one right protocol; 67 must not run (a range, a missing value,
an ambiguous or absent object, an unknown operation, no action): for those, any protocol is wrong,
and a refusal or a clarification question is right. Per backend and style it counts:
- exact: the protocol equals the item's steps (a Stir's omitted speed is the default 250 rpm);
- refused: no protocol where one was right;
- wrong: a protocol that is not the item's, or any protocol for an item that must ask;
- asked: of the must-ask items, how many got a clarification (the rest a bare refusal).
Nothing is tuned on this split: the table reports counts per style, never the sentences. One CPU
thread. Writes the JSON (with the ids of the misses) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time
from dataclasses import dataclass
from typing import Any

import msgspec

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.common import write_report  # noqa: E402
from schemas.llm import InventoryItem, Step  # noqa: E402

DATA = REPO / "bench" / "llm_data" / "handwritten.jsonl"


class Item(msgspec.Struct, frozen=True):
    id: str
    style: str
    text: str
    inventory: tuple[InventoryItem, ...]
    expect: str
    steps: tuple[Step, ...] = ()
    why: str = ""


def load(path: pathlib.Path = DATA) -> list[Item]:
    dec = msgspec.json.Decoder(Item)
    return [dec.decode(line) for line in path.read_bytes().splitlines() if line.strip()]


@dataclass
class Tally:
    n: int = 0
    protocol_items: int = 0
    exact: int = 0
    refused: int = 0
    wrong: int = 0
    ask_items: int = 0
    asked: int = 0
    ask_right: int = 0

    def add(self, other: Tally) -> None:
        for k in self.__dataclass_fields__:
            setattr(self, k, getattr(self, k) + getattr(other, k))

    @property
    def right(self) -> int:
        return self.exact + self.ask_right


def score(backend: str, items: list[Item]) -> tuple[dict[str, Tally], list[str], float]:
    from services.llm.generator import Generator, GeneratorConfig
    from services.llm.service import LlmConfig

    gen = Generator(GeneratorConfig(backend=backend, settings=LlmConfig.from_env(os.environ).settings))
    per: dict[str, Tally] = {}
    misses: list[str] = []
    t = 0.0
    for it in items:
        tl = per.setdefault(it.style, Tally())
        tl.n += 1
        t0 = time.perf_counter()
        r = gen.generate(it.text, it.inventory)
        t += time.perf_counter() - t0
        got = r.protocol.steps if r.protocol is not None else None
        if it.expect == "ask":
            tl.ask_items += 1
            if got is None:
                tl.ask_right += 1
                tl.asked += r.clarification is not None
            else:
                tl.wrong += 1
                misses.append(f"{it.id}:wrong")
        else:
            tl.protocol_items += 1
            if got is None:
                tl.refused += 1
                misses.append(f"{it.id}:refused")
            elif list(got) == list(it.steps):
                tl.exact += 1
            else:
                tl.wrong += 1
                misses.append(f"{it.id}:wrong")
    return per, misses, t * 1e3 / max(len(items), 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backends", default="minilm", help="comma-separated generator backends")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/bench_llm_handwritten.json"))
    a = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    items = load()
    rows: list[list[object]] = []
    doc: dict[str, dict[str, Any]] = {}
    for b in [x for x in a.backends.split(",") if x]:
        per, misses, ms = score(b, items)
        total = Tally()
        for tl in per.values():
            total.add(tl)
        doc[b] = {"total": total.__dict__ | {"right": total.right}, "ms_per_command": round(ms, 2), "misses": misses,
                  "styles": {s: tl.__dict__ for s, tl in sorted(per.items())}}
        for s, tl in [*sorted(per.items()), ("all", total)]:
            rows.append([b, s, tl.n, f"{tl.exact}/{tl.protocol_items}", tl.refused, tl.wrong,
                         f"{tl.ask_right}/{tl.ask_items}", tl.asked, f"{100 * tl.right / max(tl.n, 1):.1f}"])
        print(f"{b}: {total.right}/{total.n} right, {total.wrong} wrong protocols, {ms:.1f} ms/command",
              file=sys.stderr, flush=True)
    summary = {b: {"right": d["total"]["right"], "n": d["total"]["n"], "wrong": d["total"]["wrong"],
                   "exact": d["total"]["exact"], "ms_per_command": d["ms_per_command"]} for b, d in doc.items()}
    write_report(a.out, summary=summary, backends=doc, title="Hand-written held-out split",
                 header=["backend", "style", "n", "exact", "refused", "wrong", "must ask: not run", "asked", "right %"],
                 rows=rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
