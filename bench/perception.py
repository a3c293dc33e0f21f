"""Perception benchmark over seeded scenes: object pose error per camera alone and fused.

Default source ``sim``: each scene is ``services.sim.lab.Lab.reset(seed)`` (20 tagged objects,
4-7 on the grid, the rest on the storage strips), rendered by MuJoCo from both cameras, with
the calibration the sim wrote (``models/camera_calibration.json``) and the sim's body poses as
ground truth. Source ``synthetic`` keeps the phase-1 frames of ``services.perception.synthetic``
(silhouettes with 36h11 tags, supersampled, blurred, noisy) from the nominal mounts.

    python bench/perception.py --seeds 0-49 --out /tmp/perception.json
    python bench/perception.py --source synthetic --seeds 0-49 --out /tmp/perception_synth.json

For each scene the full core runs three times: on cam1's frame alone, on cam2's alone, and on
both (fused). The error of every object in the scene is its World State pose against the
ground truth; an object the mode does not localize is a failure, counted, not skipped.

The summary's headline (``summary.cam1|cam2|fused``) is each mode over its own localized objects,
with the count localized and failed. Those sets differ (fused localizes objects that only one
camera sees, with that camera's estimate, and a single camera's set leaves out the objects it
cannot see), so ``summary.common`` repeats the figures over the objects all three modes
localized: the same objects for every mode. ``summary.fused_beats`` says, per set and column,
whether fused is strictly lower than both cameras; ``summary.headline`` names the headline's set.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from collections.abc import Iterator

import numpy as np

from schemas.perception import WorldStateRequest
from services.perception.calibration import Calibration, layout_calibration, load_calibration, nominal_calibration
from services.perception.detect import DetectorConfig
from services.perception.geometry import pose_to_T
from services.perception.pipeline import PerceptionConfig, PerceptionCore
from services.perception.synthetic import RenderConfig, random_scene, render_view
from services.perception.world_state import pose_error

MODES = ("cam1", "cam2", "fused")
COLUMNS = ("pos_mm_median", "pos_mm_p95", "rot_deg_median", "rot_deg_p95")
ROOT = pathlib.Path(__file__).resolve().parents[1]
SYNTHETIC_DETECTOR = DetectorConfig(refine="subpix", fallback=None)
"""The detector of the synthetic frames: subpix alone (blurred edges suit subpix; README)."""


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


Scene = tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, "str | None"]]
"""(frames {camera: image}, ground truth {object: T_base_obj (4, 4)}, true cells {object: cell})."""


def synthetic_scenes(seeds: list[int], scale: int, n_objects: int) -> tuple[Calibration, Iterator[Scene]]:
    from models import load_labware

    lw = load_labware()
    cal = layout_calibration() if scale == 1 else scaled(layout_calibration(), scale)

    def gen() -> Iterator[Scene]:
        for seed in seeds:
            poses, cells = random_scene(seed, n_objects)
            rng = np.random.default_rng(seed)
            frames = {c: render_view(cal.camera(c), poses, lw, rng, RenderConfig()) for c in ("cam1", "cam2")}
            yield frames, poses, dict(cells)

    return cal, gen()


def sim_scenes(seeds: list[int]) -> tuple[Calibration, Iterator[Scene]]:
    from services.sim.lab import Lab

    cal = load_calibration(ROOT / "models" / "camera_calibration.json")

    def gen() -> Iterator[Scene]:
        lab = Lab()
        try:
            for seed in seeds:
                reply = lab.reset(seed)
                frames = {c: lab.render(c) for c in ("cam1", "cam2")}
                poses = {o.object_id: pose_to_T(o.T_base_obj) for o in lab.poses().objects if o.object_id != "stir_bar"}
                cells: dict[str, str | None] = {o: reply.cells.get(o) for o in poses}
                yield frames, poses, cells
        finally:
            lab.close()

    return cal, gen()


def _stats(e: np.ndarray) -> dict[str, float | None]:
    e = e.reshape(-1, 2)
    if not len(e):
        return {"pos_mm_median": None, "pos_mm_p95": None, "rot_deg_median": None, "rot_deg_p95": None}
    return {
        "pos_mm_median": float(np.median(e[:, 0])),
        "pos_mm_p95": float(np.percentile(e[:, 0], 95)),
        "rot_deg_median": float(np.median(e[:, 1])),
        "rot_deg_p95": float(np.percentile(e[:, 1], 95)),
    }


def fused_beats(rows: dict[str, dict[str, float | None]]) -> dict[str, bool]:
    """{column: fused strictly below cam1 and cam2} for rows {mode: _stats(...)}."""
    out = {}
    for col in COLUMNS:
        f, a, b = (rows[m][col] for m in ("fused", "cam1", "cam2"))
        out[col] = f is not None and a is not None and b is not None and f < a and f < b
    return out


def run(seeds: list[int], source: str = "sim", scale: int = 1, n_objects: int = 6) -> dict[str, object]:
    if source == "sim":
        cal, scenes = sim_scenes(seeds)
        pcfg = PerceptionConfig()
    elif source == "synthetic":
        cal, scenes = synthetic_scenes(seeds, scale, n_objects)
        pcfg = PerceptionConfig(detector=SYNTHETIC_DETECTOR)
    else:
        raise ValueError(f"unknown source {source!r}; valid: sim, synthetic")
    errs: dict[str, list[tuple[float, float]]] = {m: [] for m in MODES}
    common: dict[str, list[tuple[float, float]]] = {m: [] for m in MODES}
    fails: dict[str, int] = {m: 0 for m in MODES}
    ws_ms: list[float] = []
    grid_wrong = 0
    total = 0
    for frames, poses, cells in scenes:
        total += len(poses)
        got: dict[str, dict[str, tuple[float, float]]] = {}
        for mode in MODES:
            core = PerceptionCore(cal, pcfg)
            use = frames if mode == "fused" else {mode: frames[mode]}
            t0 = time.perf_counter()
            core.observe(use, stamp_ns=1, color="rgb")
            ws = core.ground(WorldStateRequest(required=tuple(sorted(poses))), stamp_ns=1)
            dt = (time.perf_counter() - t0) * 1e3
            if mode == "fused":
                ws_ms.append(dt)
            by_id = {o.id: o for o in ws.objects}
            got[mode] = {}
            for obj, T_true in poses.items():
                if obj not in by_id:
                    fails[mode] += 1
                    continue
                got[mode][obj] = pose_error(pose_to_T(by_id[obj].pose), T_true)
                errs[mode].append(got[mode][obj])
                if mode == "fused" and by_id[obj].cell != cells[obj]:
                    grid_wrong += 1
        for obj in set.intersection(*(set(got[m]) for m in MODES)):
            for m in MODES:
                common[m].append(got[m][obj])
    summary: dict[str, object] = {}
    own_rows = {m: _stats(np.array(errs[m])) for m in MODES}
    for m in MODES:
        summary[m] = {**own_rows[m], "localized": len(errs[m]), "failures": fails[m]}
    common_rows = {m: _stats(np.array(common[m])) for m in MODES}
    summary["common"] = common_rows
    summary["common_objects"] = len(common["fused"])
    summary["headline"] = "own: cam1/cam2/fused are each mode over its own localized objects; common: all three's"
    summary["fused_beats"] = {"own": fused_beats(own_rows), "common": fused_beats(common_rows)}
    summary["fusion"] = pcfg.fusion.method
    summary["objects"] = total
    summary["world_state_ms_median"] = float(np.median(ws_ms))
    summary["world_state_ms_p95"] = float(np.percentile(ws_ms, 95))
    summary["fused_grid_cell_wrong"] = grid_wrong
    i = cal.camera("cam1").intrinsics
    summary["image_px"] = [i.width_px, i.height_px]
    summary["source"] = source
    summary["synthetic"] = source == "synthetic"
    return {"summary": summary, "seeds": [seeds[0], seeds[-1]], "n_objects": n_objects if source == "synthetic" else None}


def table(summary: dict[str, object]) -> str:
    px = summary["image_px"]
    assert isinstance(px, list)
    w, h = px
    lines = [
        f"{str(summary['source']).capitalize()} scenes, {w}x{h} px, {summary['objects']} objects; World State "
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
    common = summary["common"]
    assert isinstance(common, dict)
    for m in MODES:
        c = common[m]
        lines.append(
            f"| {m}, common | {summary['common_objects']} | - | {f(c['pos_mm_median'])} | {f(c['pos_mm_p95'])} "
            f"| {f(c['rot_deg_median'])} | {f(c['rot_deg_p95'])} |"
        )
    lines.append(f"\nfused grid cell wrong: {summary['fused_grid_cell_wrong']}; fusion {summary['fusion']}")
    beats = summary["fused_beats"]
    assert isinstance(beats, dict)
    for which, cols in beats.items():
        lost = [c for c, ok in cols.items() if not ok]
        lines.append(f"fused beats both cameras ({which}): {'every column' if not lost else 'not on ' + ', '.join(lost)}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-49", help="inclusive range A-B")
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--source", choices=("sim", "synthetic"), default="sim", help="where the frames come from")
    ap.add_argument("--scale", type=int, default=1, help="synthetic: render at this multiple of the layout's resolution")
    ap.add_argument("--objects", type=int, default=6, help="synthetic: objects per scene")
    args = ap.parse_args(argv)
    res = run(parse_seeds(args.seeds), args.source, args.scale, args.objects)
    args.out.write_text(json.dumps(res, indent=2))
    summary = res["summary"]
    assert isinstance(summary, dict)
    print(table(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
