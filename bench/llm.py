"""Benchmark of the language module: paper Tables 1, 3, 5 and 6 on the project's seeded datasets.

    python bench/llm.py --seeds 0-0 --out /tmp/llm.json

Per seed: 100 iid + 100 heldout + 100 novel-verb + 100 fair (services/llm/fair.py: verbs and templates
written apart from the parser; now a dev split) + 100 dev2 (services/llm/dev2.py: a second dev split, another
chemist's phrasing, written before the parser was read) + 100 dev3 (services/llm/dev3.py: a third dev split, lab-notebook
style, written before the parser was read) + 100 dev4 (services/llm/dev4.py: a fourth dev split, terse SOP
style, written before the parser was read) + 100 dev5 (services/llm/dev5.py: a fifth dev split, chatty
conversational phrasing, written before the parser was read) + 100 dev6 (services/llm/dev6.py: a sixth dev split,
experimental-section passives, key-value records, order words and gapping, written before the parser was read)
+ 100 blind (services/llm/blind.py: written without reading the parser or the other splits' wording; the test
split nobody tunes on) NL->XDL samples (exact match after unit normalisation), 100 valid + 400 injected-error
protocols for the validator, 600 reasoner scenarios.
Failures and errors are counted as misses, never skipped. One CPU thread.

Every generator backend that can be built here is benchmarked (``backends`` in the summary); one that cannot
(a missing package, no adapter, no endpoint configured: AUTOCHEM_LLM_* as for the service) is listed under
``backends_unavailable`` with the reason. ``--backends parser,minilm`` limits the set.
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import time
from typing import Literal

import torch

from schemas.llm import Move, ReasonReply, Stir, Transfer
from services.llm.blind import blind_pairs
from services.llm.datasets import reasoner_cases, xdl_pairs
from services.llm.dev2 import dev2_pairs
from services.llm.dev3 import dev3_pairs
from services.llm.dev4 import dev4_pairs
from services.llm.dev5 import dev5_pairs
from services.llm.dev6 import dev6_pairs
from services.llm.fair import fair_pairs
from services.llm.generator import BACKENDS, BackendUnavailable, Generator, GeneratorConfig
from services.llm.reasoner import Reasoner, ReasonError
from services.llm.service import DEFAULT_BACKEND, LlmConfig
from services.llm.validator import Validator
from services.llm.xdl import render

PAPER = {"xdl_valid": "97/100 at 1.57 s (GPU)", "validator": "100/100", "tool": "93.3-100%",
         "reasoner": "100% x4, exact grid 76.5%, 66.5 ms"}


def _injections(pair, rng: random.Random) -> list[tuple[str, str]]:
    """(xdl, expected layer) for four error categories injected into a valid protocol."""
    xdl = render(pair.steps, pair.inventory)
    out = [(xdl.replace("<Procedure>", "<Procedure><Shake vessel=\"x\"/>", 1), "syntax"),
           (xdl.replace(' volume="', ' volumen="', 1) if 'volume="' in xdl else xdl.replace("/>", ' colour="red"/>', 1),
            "syntax")]
    ghost = next(f"{k}_{x}" for k in ("vial", "tube", "flask") for x in "ABCD"
                 if f"{k}_{x}" not in {i.id for i in pair.inventory})
    out.append((xdl.replace("</Procedure>", f'<Stir vessel="{ghost}" time="30 s"/></Procedure>'), "existence"))
    empty = next(f"{k}_{x}" for k in ("beaker", "flask") for x in "ABCD"
                 if f"{k}_{x}" not in {i.id for i in pair.inventory})
    out.append((xdl, f"feasibility:{empty}"))
    return out


SPLITS: tuple[Literal["iid", "heldout", "novel", "fair", "dev2", "dev3", "dev4", "dev5", "dev6", "blind"], ...] = (
    "iid", "heldout", "novel", "fair", "dev2", "dev3", "dev4", "dev5", "dev6", "blind")


def build(names: list[str]) -> tuple[dict[str, Generator], dict[str, str]]:
    import os

    settings = LlmConfig.from_env(os.environ).settings
    gens: dict[str, Generator] = {}
    missing: dict[str, str] = {}
    for name in names:
        try:
            gens[name] = Generator(GeneratorConfig(backend=name, settings=settings))
        except BackendUnavailable as exc:
            missing[name] = str(exc)
    return gens, missing


def run_seed(seed: int, gens: dict[str, Generator]) -> dict:
    val = Validator()
    res: dict = {}
    for name, gen in gens.items():
        row = {}
        for split in SPLITS:
            if split == "fair":
                pairs = fair_pairs(seed, 100)
            elif split == "dev2":
                pairs = dev2_pairs(seed, 100)
            elif split == "dev3":
                pairs = dev3_pairs(seed, 100)
            elif split == "dev4":
                pairs = dev4_pairs(seed, 100)
            elif split == "dev5":
                pairs = dev5_pairs(seed, 100)
            elif split == "dev6":
                pairs = dev6_pairs(seed, 100)
            elif split == "blind":
                pairs = blind_pairs(seed, 100)
            else:
                pairs = xdl_pairs(seed, 100, split)
            hits, t = 0, 0.0
            for p in pairs:
                t0 = time.perf_counter()
                r = gen.generate(p.text, p.inventory)
                t += time.perf_counter() - t0
                hits += r.protocol is not None and list(r.protocol.steps) == list(p.steps)
            row[split] = (hits, len(pairs), t * 1e3 / len(pairs))
        res.setdefault("backends", {})[name] = row
    # validator: 100 valid + 400 injected
    rng = random.Random(seed)
    conf: collections.Counter[str] = collections.Counter()
    for p in xdl_pairs(seed, 100, "iid"):
        conf["valid_pass" if val.validate_text(render(p.steps, p.inventory), p.inventory).ok else "valid_fail"] += 1
        for text, want in _injections(p, rng):
            inv = p.inventory
            if want.startswith("feasibility:"):
                from schemas.llm import InventoryItem
                e = want.split(":")[1]
                inv = inv + (InventoryItem(id=e, kind=e.split("_")[0]),)
                text = text.replace("</Procedure>", f'<Stir vessel="{e}" time="30 s"/></Procedure>')
                want = "feasibility"
            vr = val.validate_text(text, inv)
            conf["invalid_pass" if vr.ok else ("invalid_fail_right_layer" if vr.layer == want
                                              else "invalid_fail_wrong_layer")] += 1
    res["validator"] = dict(conf)
    # reasoner
    rsn = Reasoner()
    c: collections.Counter[str] = collections.Counter()
    tool_pairs: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    cases = reasoner_cases(seed, 600, kinds=("beaker", "flask", "tube", "bottle", "box", "vial"))
    t = 0.0
    for k in cases:
        t0 = time.perf_counter()
        rr: ReasonReply | None
        try:
            rr = rsn.reason(k.request)
        except ReasonError:
            rr = None
        t += time.perf_counter() - t0
        cur = k.request.current
        obj = cur.from_vessel if isinstance(cur, Transfer) else cur.object if isinstance(cur, Move) else cur.vessel
        key = f"{type(cur).__name__}/{obj.rsplit('_', 1)[0]}"
        tool_pairs[key][1] += 1
        if rr is None:
            continue
        cat = rr.rearrangements[0].category if rr.rearrangements else None
        c["main_tool"] += rr.main_tool == k.main_tool
        tool_pairs[key][0] += rr.main_tool == k.main_tool
        c["rearrange"] += rr.rearrange == k.rearrange
        c["aux_tool"] += rr.aux_tool == k.aux_tool
        c["grid_category"] += cat == k.category
        c["grid_exact"] += rr.target_cell == k.target_cell
        c["grid_valid"] += (rr.target_cell in k.valid_cells) if k.rearrange else (rr.target_cell is None)
    res["reasoner"] = {m: c[m] / len(cases) for m in ("main_tool", "rearrange", "aux_tool", "grid_category",
                                                      "grid_exact", "grid_valid")}
    res["reasoner_ms"] = t * 1e3 / len(cases)
    res["tool_pairs"] = {k: v[0] / v[1] for k, v in sorted(tool_pairs.items())}
    res["n_reasoner"] = len(cases)
    res["n_rearrange"] = sum(k.rearrange for k in cases)
    _ = Stir
    return res


def main() -> None:
    torch.set_num_threads(1)
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-0")
    ap.add_argument("--out", required=True)
    ap.add_argument("--backends", default=",".join(BACKENDS), help="comma-separated subset of the registry")
    a = ap.parse_args()
    lo, hi = (int(x) for x in a.seeds.split("-"))
    gens, missing = build([b for b in a.backends.split(",") if b])
    runs = [run_seed(s, gens) for s in range(lo, hi + 1)]

    def frac(name: str, split: str) -> float:
        return sum(r["backends"][name][split][0] for r in runs) / sum(r["backends"][name][split][1] for r in runs)

    v: collections.Counter[str] = collections.Counter()
    for r in runs:
        v.update(r["validator"])
    n_valid = v["valid_pass"] + v["valid_fail"]
    n_bad = v["invalid_pass"] + v["invalid_fail_right_layer"] + v["invalid_fail_wrong_layer"]
    default = DEFAULT_BACKEND if DEFAULT_BACKEND in gens else "parser"
    summary = {
        "xdl_exact_iid": frac(default, "iid"),
        "xdl_exact_heldout": frac(default, "heldout"),
        "xdl_exact_novel_verbs": frac(default, "novel"),
        "xdl_exact_fair": frac(default, "fair"),
        "xdl_exact_dev2": frac(default, "dev2"),
        "xdl_exact_dev3": frac(default, "dev3"),
        "xdl_exact_dev4": frac(default, "dev4"),
        "xdl_exact_dev5": frac(default, "dev5"),
        "xdl_exact_dev6": frac(default, "dev6"),
        "xdl_exact_blind": frac(default, "blind"),
        "validator_accuracy": (v["valid_pass"] + v["invalid_fail_right_layer"]) / (n_valid + n_bad),
        "validator_confusion": dict(v),
        "reasoner": {m: sum(r["reasoner"][m] for r in runs) / len(runs) for m in runs[0]["reasoner"]},
        "reasoner_ms": sum(r["reasoner_ms"] for r in runs) / len(runs),
        "tool_selection": {k: sum(r["tool_pairs"].get(k, 0) for r in runs) / len(runs) for k in runs[0]["tool_pairs"]},
        "ms_per_command": sum(r["backends"][default][s][2] for r in runs for s in SPLITS) / (len(SPLITS) * len(runs)),
        "backends": {n: {"xdl_exact_iid": frac(n, "iid"), "xdl_exact_heldout": frac(n, "heldout"),
                         "xdl_exact_novel_verbs": frac(n, "novel"), "xdl_exact_fair": frac(n, "fair"),
                         "xdl_exact_dev2": frac(n, "dev2"), "xdl_exact_dev3": frac(n, "dev3"),
                         "xdl_exact_dev4": frac(n, "dev4"), "xdl_exact_dev5": frac(n, "dev5"),
                         "xdl_exact_dev6": frac(n, "dev6"),
                         "xdl_exact_blind": frac(n, "blind"),
                         "ms_per_command": sum(r["backends"][n][s][2] for r in runs for s in SPLITS)
                         / (len(SPLITS) * len(runs))} for n in gens},
        "backends_unavailable": missing,
        "default_backend": default,
        "seeds": a.seeds,
        "paper": PAPER,
    }
    with open(a.out, "w") as f:
        json.dump({"summary": summary, "runs": runs}, f, indent=2)
    s = summary
    print("| metric | here | paper |\n|---|---|---|")
    print(f"| XDL exact, iid | {s['xdl_exact_iid']:.1%} | {PAPER['xdl_valid']} |")
    print(f"| XDL exact, held-out phrasing | {s['xdl_exact_heldout']:.1%} | - |")
    print(f"| XDL exact, verbs outside the parser lexicon | {s['xdl_exact_novel_verbs']:.1%} | - |")
    print(f"| XDL exact, fair (dev: verbs/templates written apart from the parser) | {s['xdl_exact_fair']:.1%} | - |")
    print(f"| XDL exact, dev2 (dev: another chemist's phrasing) | {s['xdl_exact_dev2']:.1%} | - |")
    print(f"| XDL exact, dev3 (dev: lab-notebook phrasing) | {s['xdl_exact_dev3']:.1%} | - |")
    print(f"| XDL exact, dev4 (dev: terse SOP phrasing) | {s['xdl_exact_dev4']:.1%} | - |")
    print(f"| XDL exact, dev5 (dev: chatty conversational phrasing) | {s['xdl_exact_dev5']:.1%} | - |")
    print(f"| XDL exact, dev6 (dev: passives, records, order words, gapping) | {s['xdl_exact_dev6']:.1%} | - |")
    print(f"| XDL exact, blind test (written without reading the parser) | {s['xdl_exact_blind']:.1%} | - |")
    print(f"| ms per command ({default}) | {s['ms_per_command']:.2f} | 1570 |")
    print(f"| validator accuracy ({n_valid} valid + {n_bad} injected) | {s['validator_accuracy']:.1%} | "
          f"{PAPER['validator']} |")
    for m, x in s["reasoner"].items():
        print(f"| reasoner {m} | {x:.1%} | {'76.5%' if m == 'grid_exact' else '100%'} |")
    print(f"| reasoner ms per call | {s['reasoner_ms']:.3f} | 66.5 |")
    for k, x in s["tool_selection"].items():
        print(f"| tool selection {k} | {x:.1%} | {PAPER['tool']} |")
    print("\n| backend | iid | heldout | novel verbs | fair (dev) | dev2 (dev) | dev3 (dev) | dev4 (dev) | dev5 (dev) |"
          " dev6 (dev) | blind (test) | ms/command |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n, b in s["backends"].items():
        print(f"| {n} | {b['xdl_exact_iid']:.1%} | {b['xdl_exact_heldout']:.1%} | {b['xdl_exact_novel_verbs']:.1%} | "
              f"{b['xdl_exact_fair']:.1%} | {b['xdl_exact_dev2']:.1%} | {b['xdl_exact_dev3']:.1%} | "
              f"{b['xdl_exact_dev4']:.1%} | {b['xdl_exact_dev5']:.1%} | {b['xdl_exact_dev6']:.1%} | "
              f"{b['xdl_exact_blind']:.1%} | "
              f"{b['ms_per_command']:.1f} |")
    for n, why in missing.items():
        print(f"| {n} | unavailable: {why} | | | | | | | | | | |")


if __name__ == "__main__":
    main()
