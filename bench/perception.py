"""Perception benchmark over seeded scenes: object pose error per camera alone and fused.

SYNTHETIC until the sim's renders exist: each scene is drawn by
``services.perception.synthetic`` (labware silhouettes with 36h11 tags, supersampled, blurred,
noisy) from the nominal camera mounts of ``models/lab_layout.json``.

    python bench/perception.py --seeds 0-49 --out /tmp/perception.json
    python bench/perception.py --seeds 0-49 --scale 2 --out /tmp/perception_1280.json

For each scene the full core runs three times: on cam1's frame alone, on cam2's alone, and on
both (fused). The error of every object in the scene is its World State pose against the
ground truth; an object the mode does not localize is a failure, counted, not skipped.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

from schemas.perception import WorldStateRequest
from services.perception.calibration import Calibration, layout_calibration, nominal_calibration
from services.perception.geometry import pose_to_T
from services.perception.pipeline import PerceptionConfig, PerceptionCore
from services.perception.synthetic import RenderConfig, random_scene, render_view
from services.perception.world_state import pose_error

MODES = ("cam1", "cam2", "fused")


def parse_seeds(text: str) -> list[int]:
    """``A-B`` (inclusive) or a single seed."""
    a, _, b = text.partition("-")
    lo, hi = int(a), int(b or a)
    if hi < lo:
        raise ValueError(f"--seeds {text}: the range is empty")
    return list(range(lo, hi + 1))


def scaled(cal: Calibration, k: int) -> Calibration:
    """The same mounts and field of view at k times the resolution."""
    c = cal.camera("cam1").intrinsics
    mounts = {}
    for name, cc in cal.cameras.items():
        T = cc.T()
        mounts[name] = (tuple(T[:3, 3]), tuple(T[:3, 3] + T[:3, 2]))
    fovy = float(np.degrees(2 * np.arctan((c.height_px / 2) / c.fy)))
    return nominal_calibration(mounts, fovy, c.width_px * k, c.height_px * k)


def run(seeds: list[int], scale: int, n_objects: int) -> dict[str, object]:
    from models import load_labware

    lw = load_labware()
    cal = layout_calibration() if scale == 1 else scaled(layout_calibration(), scale)
    errs: dict[str, list[tuple[float, float]]] = {m: [] for m in MODES}
    fails: dict[str, int] = {m: 0 for m in MODES}
    ws_ms: list[float] = []
    grid_wrong = 0
    total = 0
    for seed in seeds:
        poses, cells = random_scene(seed, n_objects)
        rng = np.random.default_rng(seed)
        frames = {c: render_view(cal.camera(c), poses, lw, rng, RenderConfig()) for c in ("cam1", "cam2")}
        total += len(poses)
        for mode in MODES:
            core = PerceptionCore(cal, PerceptionConfig())
            use = frames if mode == "fused" else {mode: frames[mode]}
            t0 = time.perf_counter()
            core.observe(use, stamp_ns=1)
            ws = core.ground(WorldStateRequest(required=tuple(sorted(poses))), stamp_ns=1)
            dt = (time.perf_counter() - t0) * 1e3
            if mode == "fused":
                ws_ms.append(dt)
            got = {o.id: o for o in ws.objects}
            for obj, T_true in poses.items():
                if obj not in got:
                    fails[mode] += 1
                    continue
                errs[mode].append(pose_error(pose_to_T(got[obj].pose), T_true))
                if mode == "fused" and got[obj].cell != cells[obj]:
                    grid_wrong += 1
    summary: dict[str, object] = {}
    for m in MODES:
        e = np.array(errs[m]).reshape(-1, 2)
        summary[m] = {
            "pos_mm_median": float(np.median(e[:, 0])) if len(e) else None,
            "pos_mm_p95": float(np.percentile(e[:, 0], 95)) if len(e) else None,
            "rot_deg_median": float(np.median(e[:, 1])) if len(e) else None,
            "rot_deg_p95": float(np.percentile(e[:, 1], 95)) if len(e) else None,
            "localized": len(e),
            "failures": fails[m],
        }
    summary["objects"] = total
    summary["world_state_ms_median"] = float(np.median(ws_ms))
    summary["world_state_ms_p95"] = float(np.percentile(ws_ms, 95))
    summary["fused_grid_cell_wrong"] = grid_wrong
    i = cal.camera("cam1").intrinsics
    summary["image_px"] = [i.width_px, i.height_px]
    summary["synthetic"] = True
    return {"summary": summary, "seeds": [seeds[0], seeds[-1]], "n_objects": n_objects}


def table(summary: dict[str, object]) -> str:
    px = summary["image_px"]
    assert isinstance(px, list)
    w, h = px
    lines = [
        f"Synthetic scenes, {w}x{h} px, {summary['objects']} objects; World State "
        f"{summary['world_state_ms_median']:.1f} ms median ({summary['world_state_ms_p95']:.1f} p95)",
        "",
        "| mode | localized | failures | pos mm median | pos mm p95 | rot deg median | rot deg p95 |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in MODES:
        s = summary[m]
        assert isinstance(s, dict)

        def f(x: object) -> str:
            return "-" if x is None else f"{x:.2f}"

        lines.append(
            f"| {m} | {s['localized']} | {s['failures']} | {f(s['pos_mm_median'])} | {f(s['pos_mm_p95'])} "
            f"| {f(s['rot_deg_median'])} | {f(s['rot_deg_p95'])} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-49", help="inclusive range A-B")
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--scale", type=int, default=1, help="render at this multiple of the layout's resolution")
    ap.add_argument("--objects", type=int, default=6, help="objects per scene")
    args = ap.parse_args(argv)
    res = run(parse_seeds(args.seeds), args.scale, args.objects)
    args.out.write_text(json.dumps(res, indent=2))
    summary = res["summary"]
    assert isinstance(summary, dict)
    print(table(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
