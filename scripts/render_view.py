"""Render what a Foxglove 3D panel and Image panel show of a recording, offscreen, to a PNG.

    python scripts/render_view.py run.mcap --out docs/img/view.png
    python scripts/render_view.py run.mcap --out view.png --at-s 12.5 --camera cam2

It reads the file with the ``mcap`` library alone and draws the recorded Foxglove messages
themselves: the transforms of ``lab/viz/state/tf`` (the latest of each frame at ``--at-s`` seconds
after the first viz message, default the end), the entities of ``lab/viz/state/robot``, ``scene`` and ``plan``
(each placed through its frame), and the camera's ``foxglove.CompressedImage`` beside them. So the
picture is the recording's content drawn by matplotlib, not a screenshot of Foxglove itself.
Exit codes: 0 written, 1 the file lacks the channels, 2 bad usage.
"""

from __future__ import annotations

import argparse
import base64
import json
import sys
from collections.abc import Iterator
from typing import Any

import cv2
import matplotlib
import numpy as np
from mcap.reader import make_reader

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

TF, SCENES = "lab/viz/state/tf", ("lab/viz/state/robot", "lab/viz/state/scene", "lab/viz/state/plan")
ROOT_FRAME = "base"
Json = dict[str, Any]


def rot(q: Json) -> np.ndarray:
    """foxglove Quaternion {x, y, z, w} -> 3x3 rotation matrix."""
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix(position: Json, orientation: Json) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot(orientation)
    T[:3, 3] = [position["x"], position["y"], position["z"]]
    return T


Recorded = tuple[dict[str, Json], dict[str, dict[str, Json]], Json | None, float]


def read(path: str, at_s: float | None, camera_topic: str) -> Recorded:
    """The latest transform per child frame, the live entities per scene topic and the latest image of
    ``camera`` up to ``at_s`` s after the first of these messages; and the time used (s from it)."""
    tfs: dict[str, Json] = {}
    entities: dict[str, dict[str, Json]] = {t: {} for t in SCENES}
    image: Json | None = None
    with open(path, "rb") as f:
        t0: int | None = None
        t_used = 0.0
        for schema, channel, message in make_reader(f).iter_messages(topics=[TF, *SCENES, camera_topic],
                                                                            log_time_order=True):
            t0 = message.log_time if t0 is None else t0
            t_s = (message.log_time - t0) / 1e9
            if at_s is not None and t_s > at_s:
                break
            if schema is None or not schema.name.startswith("foxglove."):
                continue
            msg = json.loads(message.data)
            t_used = t_s
            if channel.topic == TF:
                for tr in msg["transforms"]:
                    tfs[tr["child_frame_id"]] = tr
            elif channel.topic in entities:
                live = entities[channel.topic]
                for d in msg["deletions"]:
                    if d["type"] == 1:
                        live.clear()
                    else:
                        live.pop(d["id"], None)
                for e in msg["entities"]:
                    live[e["id"]] = e
            elif schema.name == "foxglove.CompressedImage" and channel.topic == camera_topic:
                image = msg
    return tfs, entities, image, t_used


def frame_pose(frame: str, tfs: dict[str, Json]) -> np.ndarray | None:
    """T_base_frame through the transform tree, or None when the chain does not reach ``base``."""
    T = np.eye(4)
    seen = set()
    while frame != ROOT_FRAME:
        tr = tfs.get(frame)
        if tr is None or frame in seen:
            return None
        seen.add(frame)
        T = matrix(tr["translation"], tr["rotation"]) @ T
        frame = tr["parent_frame_id"]
    return T


def rgba(c: Json) -> tuple[float, float, float, float]:
    return c["r"], c["g"], c["b"], c["a"]


def _apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def cube_faces(size: Json) -> Iterator[np.ndarray]:
    hx, hy, hz = size["x"] / 2, size["y"] / 2, size["z"] / 2
    v = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    for face in ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)):
        yield v[list(face)]


def draw_entity(ax: Any, e: Json, T_frame: np.ndarray) -> None:
    for c in e["cubes"]:
        T = T_frame @ matrix(c["pose"]["position"], c["pose"]["orientation"])
        ax.add_collection3d(Poly3DCollection([_apply(T, f) for f in cube_faces(c["size"])], facecolor=rgba(c["color"]),
                                             edgecolor=(0, 0, 0, 0.15), linewidths=0.3))
    u = np.linspace(0, 2 * np.pi, 16)
    for c in e["cylinders"]:
        T = T_frame @ matrix(c["pose"]["position"], c["pose"]["orientation"])
        r, h = c["size"]["x"] / 2, c["size"]["z"]
        zz = np.array([-h / 2, h / 2])
        pts = np.stack([np.outer(np.cos(u), np.ones(2)) * r, np.outer(np.sin(u), np.ones(2)) * r,
                        np.outer(np.ones_like(u), zz)], axis=-1)
        w = _apply(T, pts.reshape(-1, 3)).reshape(pts.shape)
        ax.plot_surface(w[..., 0], w[..., 1], w[..., 2], color=rgba(c["color"]), linewidth=0, shade=True)
    v = np.linspace(0, np.pi, 8)
    for s in e["spheres"]:
        T = T_frame @ matrix(s["pose"]["position"], s["pose"].get("orientation", {"x": 0, "y": 0, "z": 0, "w": 1}))
        r = s["size"]["x"] / 2
        pts = np.stack([np.outer(np.cos(u), np.sin(v)) * r, np.outer(np.sin(u), np.sin(v)) * r,
                        np.outer(np.ones_like(u), np.cos(v)) * r], axis=-1)
        w = _apply(T, pts.reshape(-1, 3)).reshape(pts.shape)
        ax.plot_surface(w[..., 0], w[..., 1], w[..., 2], color=rgba(s["color"]), linewidth=0, shade=True)
    for ln in e["lines"]:
        T = T_frame @ matrix(ln["pose"]["position"], ln["pose"]["orientation"])
        p = _apply(T, np.array([[q["x"], q["y"], q["z"]] for q in ln["points"]]))
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=rgba(ln["color"]), linewidth=2)
    for t in e["texts"]:
        p = _apply(T_frame @ matrix(t["pose"]["position"], t["pose"]["orientation"]), np.zeros((1, 3)))[0]
        ax.text(p[0], p[1], p[2], t["text"], fontsize=6, color="black")


def order(e: Json) -> int:
    """Painter's order: the table, then the cells, then everything else."""
    return 0 if e["id"] == "table" else 1 if e["id"].startswith("cell/") else 2


def render(path: str, out: str, at_s: float | None, camera: str = "cam1") -> int:
    camera_topic = f"lab/viz/state/{camera}"
    tfs, entities, image, t_used = read(path, at_s, camera_topic)
    drawable = sum(len(v) for v in entities.values())
    if not tfs or not drawable:
        print(f"{path}: no foxglove.FrameTransforms or SceneUpdate on {TF}, {', '.join(SCENES)} "
              f"(was the viz service running?)", file=sys.stderr)
        return 1
    fig = plt.figure(figsize=(12, 5.2), dpi=110)
    # matplotlib sorts whole collections by depth, which puts the table over everything on it: draw
    # in order instead, the fixed lab first (``ORDER``)
    ax = fig.add_subplot(1, 2 if image else 1, 1, projection="3d", computed_zorder=False)
    skipped = 0
    for topic in SCENES:
        for e in sorted(entities[topic].values(), key=order):
            T = frame_pose(e["frame_id"], tfs)
            if T is None:
                skipped += 1
                continue
            draw_entity(ax, e, T)
    ax.set_xlim(-0.45, 0.85)
    ax.set_ylim(-0.65, 0.65)
    ax.set_zlim(-0.05, 1.0)
    ax.set_box_aspect((1.3, 1.3, 1.05))
    ax.view_init(elev=32, azim=-35)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"3D: {drawable - skipped} entities, {len(tfs)} frames at {t_used:.1f} s", fontsize=9)
    img = None if image is None else cv2.imdecode(np.frombuffer(base64.b64decode(image["data"]), np.uint8),
                                                  cv2.IMREAD_COLOR)
    if image is not None and img is not None:
        ax2 = fig.add_subplot(1, 2, 2)
        ax2.imshow(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        ax2.set_axis_off()
        ax2.set_title(f"{camera_topic} ({image['format']})", fontsize=9)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}: {drawable - skipped} entities ({skipped} without a frame), {len(tfs)} frames, "
          f"at {t_used:.1f} s", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("mcap", help="a recording holding the lab/viz/* channels")
    p.add_argument("--out", required=True, help="the PNG to write")
    p.add_argument("--at-s", type=float, help="seconds after the first viz message (default: the end)")
    p.add_argument("--camera", default="cam1", choices=("cam1", "cam2"), help="the camera drawn beside (cam1)")
    args = p.parse_args(argv)
    return render(args.mcap, args.out, args.at_s, args.camera)


if __name__ == "__main__":
    sys.exit(main())
