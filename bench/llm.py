"""Benchmark of the language module: paper Tables 1, 3, 5 and 6 on the project's seeded datasets.

    python bench/llm.py --seeds 0-0 --out /tmp/llm.json

Per seed, 100 NL->XDL samples of each split (exact match after unit normalisation): iid, heldout and
novel-verb (bench/llm_data/templates.py), and the hand-written development splits of bench/llm_data/: indirect
(verbs and sentence shapes where the operator is not the first word), passive (passives, object first, purpose
clauses, number words), notebook (lab-notebook lines, asides, arrows), sop (terse SOP steps, unusual units),
chatty (conversational requests, self-corrections) and structures (experimental-section passives, key-value
records, order words, gapping); then blind (bench/llm_data/blind.py: written without reading the parser or the
other splits' wording; the test split nobody tunes on). Also 100 valid + 400 injected-error protocols for the
validator and 600 reasoner scenarios (bench/llm_data/reasoner_scenes.py). The development splits' wording, too,
was written without reading the parser.
Failures and errors are counted as misses, never skipped. One CPU thread.

Every generator backend that can be built here is benchmarked (``backends`` in the summary); one that cannot
(a missing package, no adapter, no endpoint configured: AUTOCHEM_LLM_* as for the service) is listed under
``backends_unavailable`` with the reason. ``--backends parser,minilm`` limits the set.
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib
import random
import sys
import time
from typing import Literal

import torch

from bench.common import parse_seeds
from bench.llm_data.blind import blind_pairs
from bench.llm_data.chatty import chatty_pairs
from bench.llm_data.indirect import indirect_pairs
from bench.llm_data.notebook import notebook_pairs
from bench.llm_data.passive import passive_pairs
from bench.llm_data.reasoner_scenes import reasoner_cases
from bench.llm_data.sop import sop_pairs
from bench.llm_data.structures import structures_pairs
from bench.llm_data.templates import xdl_pairs
from schemas.llm import Move, ReasonReply, Stir, Transfer
from services.llm.backend import BackendUnavailable
from services.llm.generator import BACKENDS, Generator, GeneratorConfig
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


SplitName = Literal["iid", "heldout", "novel", "indirect", "passive", "notebook", "sop", "chatty", "structures", "blind"]
SPLITS: tuple[SplitName, ...] = (
    "iid", "heldout", "novel", "indirect", "passive", "notebook", "sop", "chatty", "structures", "blind")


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


PAIRS = {"indirect": indirect_pairs, "passive": passive_pairs, "notebook": notebook_pairs, "sop": sop_pairs,
         "chatty": chatty_pairs, "structures": structures_pairs, "blind": blind_pairs}


def split_pairs(split: str, seed: int, n: int) -> list:
    """The ``n`` samples of ``split`` for ``seed``, as every backend sees them."""
    return PAIRS[split](seed, n) if split in PAIRS else xdl_pairs(seed, n, split)  # type: ignore[arg-type]


REASONER_METRICS = ("main_tool", "rearrange", "aux_tool", "grid_category", "grid_exact", "grid_valid")


def _model_answered(gen: Generator) -> bool:
    """A combined backend (services/llm/fallback.py) handed the last command to its model."""
    second = getattr(gen.backend, "second", None)
    return second is not None and getattr(gen.backend, "last_source", "") == second.name


def run_seed(seed: int, gens: dict[str, Generator], splits: tuple[str, ...] = SPLITS, n: int = 100,
             log=lambda *_: None) -> dict:
    val = Validator()
    res: dict = {}
    for name, gen in gens.items():
        row = {}
        for split in splits:
            pairs = split_pairs(split, seed, n)
            hits, t, second, wrong, model_right = 0, 0.0, 0, 0, 0
            for p in pairs:
                t0 = time.perf_counter()
                r = gen.generate(p.text, p.inventory)
                t += time.perf_counter() - t0
                exact = r.protocol is not None and list(r.protocol.steps) == list(p.steps)
                hits += exact
                wrong += r.protocol is not None and not exact  # a protocol that is not the instruction's
                by_model = _model_answered(gen)
                second += by_model
                model_right += by_model and exact
            # (exact, n, ms per command, answered by the model, wrong protocols, exact among the model's)
            row[split] = (hits, len(pairs), t * 1e3 / len(pairs), second, wrong, model_right)
            log(f"seed {seed} {name:>16} {split:>8}: {hits}/{len(pairs)} exact, {wrong} wrong protocols, "
                f"{t * 1e3 / len(pairs):.1f} ms/command"
                + (f", {second} handed to the model ({model_right} exact)" if second else ""))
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
        if not k.placeable:  # the blockers cannot all be placed: a refusal is right on every output
            for m in REASONER_METRICS:
                c[m] += rr is None
            tool_pairs[key][0] += rr is None
            c["refusals_expected"] += 1
            continue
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
    res["reasoner"] = {m: c[m] / len(cases) for m in REASONER_METRICS}
    res["reasoner_ms"] = t * 1e3 / len(cases)
    res["reasoner_refusals_expected"] = c["refusals_expected"]
    res["tool_pairs"] = {k: v[0] / v[1] for k, v in sorted(tool_pairs.items())}
    res["n_reasoner"] = len(cases)
    res["n_rearrange"] = sum(k.rearrange for k in cases)
    _ = Stir
    return res


LABELS = {"iid": "iid", "heldout": "held-out phrasing", "novel": "verbs outside the parser lexicon",
          "indirect": "indirect (dev: verbs/templates written apart from the parser)",
          "passive": "passive (dev: passives, object first, purpose clauses)",
          "notebook": "notebook (dev: lab-notebook phrasing)", "sop": "sop (dev: terse SOP phrasing)",
          "chatty": "chatty (dev: chatty conversational phrasing)",
          "structures": "structures (dev: experimental-section passives, records, order words, gapping)",
          "blind": "blind test (written without reading the parser)"}
KEYS = {"novel": "xdl_exact_novel_verbs"}


def _key(split: str) -> str:
    return KEYS.get(split, f"xdl_exact_{split}")


def main() -> None:
    torch.set_num_threads(1)
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-0")
    ap.add_argument("--out", required=True, help="JSON file; the Markdown table goes beside it (.md) and to stdout")
    ap.add_argument("--backends", default=",".join(BACKENDS), help="comma-separated subset of the registry")
    ap.add_argument("--splits", default=",".join(SPLITS), help="comma-separated subset of " + ",".join(SPLITS))
    ap.add_argument("--per-split", type=int, default=100, help="samples per split and seed")
    a = ap.parse_args()
    try:
        seeds = parse_seeds(a.seeds)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    splits = tuple(x for x in a.splits.split(",") if x)
    if unknown := [x for x in splits if x not in SPLITS]:
        raise SystemExit(f"unknown splits {unknown}; splits: {', '.join(SPLITS)}")
    gens, missing = build([b for b in a.backends.split(",") if b])
    if not gens:
        raise SystemExit(f"no backend can be built here: {missing}")
    runs = [run_seed(s, gens, splits, a.per_split, log=lambda m: print(m, file=sys.stderr, flush=True))
            for s in seeds]

    def frac(name: str, split: str) -> float:
        return sum(r["backends"][name][split][0] for r in runs) / sum(r["backends"][name][split][1] for r in runs)

    def ms(name: str) -> float:
        return sum(r["backends"][name][x][2] for r in runs for x in splits) / (len(splits) * len(runs))

    def total(name: str, col: int) -> int:
        return sum(r["backends"][name][x][col] for r in runs for x in splits)

    def model_share(name: str) -> float:
        return total(name, 3) / total(name, 1)

    v: collections.Counter[str] = collections.Counter()
    for r in runs:
        v.update(r["validator"])
    n_valid = v["valid_pass"] + v["valid_fail"]
    n_bad = v["invalid_pass"] + v["invalid_fail_right_layer"] + v["invalid_fail_wrong_layer"]
    default = DEFAULT_BACKEND if DEFAULT_BACKEND in gens else next(iter(gens))
    summary = {
        **{_key(x): frac(default, x) for x in splits},
        "validator_accuracy": (v["valid_pass"] + v["invalid_fail_right_layer"]) / (n_valid + n_bad),
        "validator_confusion": dict(v),
        "reasoner": {m: sum(r["reasoner"][m] for r in runs) / len(runs) for m in runs[0]["reasoner"]},
        "reasoner_ms": sum(r["reasoner_ms"] for r in runs) / len(runs),
        "tool_selection": {k: sum(r["tool_pairs"].get(k, 0) for r in runs) / len(runs) for k in runs[0]["tool_pairs"]},
        "ms_per_command": ms(default),
        "backends": {n: {**{_key(x): frac(n, x) for x in splits}, "ms_per_command": ms(n),
                         "model_share": model_share(n), "wrong_protocols": total(n, 4),
                         "model_answers": total(n, 3), "model_answers_exact": total(n, 5)} for n in gens},
        "backends_unavailable": missing,
        "default_backend": default,
        "seeds": a.seeds,
        "splits": list(splits),
        "per_split": a.per_split,
        "paper": PAPER,
    }
    with open(a.out, "w") as f:
        json.dump({"summary": summary, "runs": runs}, f, indent=2)
    s = summary
    lines = ["| metric | here | paper |", "|---|---|---|"]
    lines += [f"| XDL exact, {LABELS[x]} | {s[_key(x)]:.1%} | {PAPER['xdl_valid'] if x == 'iid' else '-'} |"
              for x in splits]
    lines += [f"| ms per command ({default}) | {s['ms_per_command']:.2f} | 1570 |",
              f"| validator accuracy ({n_valid} valid + {n_bad} injected) | {s['validator_accuracy']:.1%} | "
              f"{PAPER['validator']} |"]
    lines += [f"| reasoner {m} | {x:.1%} | {'76.5%' if m == 'grid_exact' else '100%'} |" for m, x in s["reasoner"].items()]
    lines.append(f"| reasoner ms per call | {s['reasoner_ms']:.3f} | 66.5 |")
    lines += [f"| tool selection {k} | {x:.1%} | {PAPER['tool']} |" for k, x in s["tool_selection"].items()]
    head = {x: x + (" (dev)" if "(dev" in LABELS[x] else " (test)" if x == "blind" else "") for x in splits}
    lines += ["", "| backend | " + " | ".join(head[x] for x in splits)
              + " | ms/command | wrong protocols | handed to the model (exact) |", "|---|" + "---|" * (len(splits) + 3)]
    lines += [f"| {n} | " + " | ".join(f"{b[_key(x)]:.1%}" for x in splits)
              + f" | {b['ms_per_command']:.1f} | {b['wrong_protocols']} | "
              f"{b['model_answers']} ({b['model_answers_exact']}) |" for n, b in s["backends"].items()]
    lines += [f"| {n} | unavailable: {why} |" for n, why in missing.items()]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    pathlib.Path(a.out).with_suffix(".md").write_text(text)


if __name__ == "__main__":
    main()
