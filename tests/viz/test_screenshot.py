"""scripts/screenshot_view.py: a recording's Foxglove messages become the page's view.json, and headless
Chromium draws that page to a PNG (where a Chromium binary is installed)."""

from __future__ import annotations

import base64
import importlib
import json
import pathlib
import subprocess
import sys
from collections.abc import Iterator
from types import ModuleType
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.writer import Writer

from tests.viz.foxglove_schemas import published_schema, validate

REPO = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "screenshot_view.py"
T0_NS = 1_800_000_000_000_000_000
RED = {"r": 1.0, "g": 0.0, "b": 0.0, "a": 1.0}
WHITE = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
Json = dict[str, Any]


@pytest.fixture
def shot(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    """The script as a module (it imports ``render_view`` from beside it, as it does when run)."""
    monkeypatch.syspath_prepend(str(REPO / "scripts"))
    return importlib.import_module("screenshot_view")


def stamp(t_s: float) -> Json:
    ns = T0_NS + int(t_s * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def pose(x: float, y: float, z: float) -> Json:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def transform(t_s: float, parent: str, child: str, x: float) -> Json:
    return {"timestamp": stamp(t_s), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": x, "y": 0.0, "z": 0.0}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def entity(t_s: float, frame: str, eid: str, **primitives: list[Json]) -> Json:
    e: Json = {"timestamp": stamp(t_s), "frame_id": frame, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
               "frame_locked": True, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        e[kind] = primitives.get(kind, [])
    return e


def png_bytes(bgr: tuple[int, int, int]) -> bytes:
    ok, buf = cv2.imencode(".png", np.full((30, 40, 3), bgr, np.uint8))
    assert ok
    return buf.tobytes()


GREEN_PNG = png_bytes((0, 255, 0))
# at the page's camera target, so in the middle of the 3D canvas
RED_CUBE = {"pose": pose(0.3, 0.0, 0.15), "size": {"x": 0.25, "y": 0.25, "z": 0.25}, "color": RED}
LABEL = {"pose": pose(0.0, 0.0, 0.1), "billboard": True, "font_size": 14.0, "scale_invariant": True,
         "color": WHITE, "text": "beaker_T"}
MESSAGES: list[tuple[float, str, str, Json]] = [
    (0.0, "lab/viz/state/tf", "foxglove.FrameTransforms", {"transforms": [transform(0.0, "base", "beaker_T", 0.1)]}),
    (0.0, "lab/viz/state/scene", "foxglove.SceneUpdate", {"deletions": [], "entities": [
        entity(0.0, "base", "red", cubes=[RED_CUBE]),
        entity(0.0, "beaker_T", "object/beaker_T", cylinders=[{
            "pose": pose(0.0, 0.0, 0.0), "size": {"x": 0.06, "y": 0.06, "z": 0.1}, "bottom_scale": 1.0,
            "top_scale": 1.0, "color": {"r": 0.6, "g": 0.85, "b": 1.0, "a": 0.6}}], texts=[LABEL]),
        entity(0.0, "nowhere", "ghost", cubes=[RED_CUBE])]}),
    (0.0, "lab/viz/state/cam1", "foxglove.CompressedImage", {
        "timestamp": stamp(0.0), "frame_id": "cam1", "data": base64.b64encode(GREEN_PNG).decode(), "format": "png"}),
    (1.0, "lab/viz/state/tf", "foxglove.FrameTransforms", {"transforms": [transform(1.0, "base", "beaker_T", 0.2)]}),
    (1.0, "lab/viz/state/scene", "foxglove.SceneUpdate", {
        "deletions": [{"timestamp": stamp(1.0), "type": 0, "id": "ghost"}], "entities": []}),
    (1.0, "lab/viz/state/plan", "foxglove.SceneUpdate", {"deletions": [], "entities": [
        entity(1.0, "base", "plan", lines=[{
            "type": 0, "pose": pose(0.0, 0.0, 0.0), "thickness": 2.0, "scale_invariant": True,
            "points": [{"x": 0.3, "y": -0.2, "z": 0.3}, {"x": 0.3, "y": 0.2, "z": 0.3}],
            "color": {"r": 0.1, "g": 0.9, "b": 0.3, "a": 1.0}, "colors": [], "indices": []}])]}),
    (1.5, "lab/viz/state/plan", "foxglove.SceneUpdate", {
        "deletions": [{"timestamp": stamp(1.5), "type": 1, "id": ""}], "entities": []}),
]


def write_recording(path: pathlib.Path, messages: list[tuple[float, str, str, Json]]) -> pathlib.Path:
    """An MCAP as the recorder writes the viz channels: json messages under Foxglove's JSON Schemas."""
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        channels: dict[str, int] = {}
        for t_s, topic, name, msg in messages:
            validate(name, msg)
            if topic not in channels:
                sid = w.register_schema(name=name, encoding="jsonschema",
                                        data=json.dumps(published_schema(name)).encode())
                channels[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            ns = T0_NS + int(t_s * 1e9)
            w.add_message(channel_id=channels[topic], log_time=ns, publish_time=ns, data=json.dumps(msg).encode())
        w.finish()
    return path


@pytest.fixture
def tiny(tmp_path: pathlib.Path) -> Iterator[pathlib.Path]:
    yield write_recording(tmp_path / "tiny.mcap", MESSAGES)


def view_at(shot: ModuleType, path: pathlib.Path, at_s: float | None) -> Json:
    view: Json = shot.page_view(*shot.read(str(path), at_s, "lab/viz/state/cam1"), camera_topic="lab/viz/state/cam1",
                                title=path.name)
    return view


def ids(view: Json, topic: str) -> set[str]:
    return {e["id"] for e in view["scenes"][f"lab/viz/state/{topic}"]["entities"]}


def test_the_page_gets_the_messages_the_panels_hold_at_the_chosen_time(shot: ModuleType,
                                                                         tiny: pathlib.Path) -> None:
    early = view_at(shot, tiny, 0.5)
    assert [t["translation"]["x"] for t in early["tf"]["transforms"]] == [0.1]
    assert ids(early, "scene") == {"red", "object/beaker_T", "ghost"} and ids(early, "plan") == set()
    assert early["image"]["topic"] == "lab/viz/state/cam1"
    assert base64.b64decode(early["image"]["message"]["data"]) == GREEN_PNG
    assert early["title"] == "tiny.mcap at 0.0 s" and early["root_frame"] == "base"
    mid = view_at(shot, tiny, 1.2)
    assert ids(mid, "scene") == {"red", "object/beaker_T"}  # the deletion of "ghost" applied
    assert ids(mid, "plan") == {"plan"} and mid["title"] == "tiny.mcap at 1.0 s"
    end = view_at(shot, tiny, None)
    assert [t["translation"]["x"] for t in end["tf"]["transforms"]] == [0.2]
    assert ids(end, "plan") == set()  # DELETE_ALL at 1.5 s
    assert end["time_s"] == pytest.approx(1.5)
    # what the page is given is Foxglove's own messages, valid under the published schemas
    validate("foxglove.FrameTransforms", end["tf"])
    for topic in ("robot", "scene", "plan"):
        validate("foxglove.SceneUpdate", mid["scenes"][f"lab/viz/state/{topic}"])
    validate("foxglove.CompressedImage", end["image"]["message"])
    assert json.loads(json.dumps(end)) == end  # plain JSON, as the page fetches it


def test_the_page_is_written_with_three_js_and_its_licence_beside_it(shot: ModuleType, tiny: pathlib.Path,
                                                                       tmp_path: pathlib.Path) -> None:
    shot.write_page(view_at(shot, tiny, None), tmp_path / "page")
    names = {p.name for p in (tmp_path / "page").iterdir()}
    assert names == {"index.html", "view.js", "three.module.min.js", "three.LICENSE", "view.json"}
    assert json.loads((tmp_path / "page" / "view.json").read_text())["scenes"]["lab/viz/state/scene"]["entities"]
    assert "MIT" in (tmp_path / "page" / "three.LICENSE").read_text()
    assert 'import * as THREE from "./three.module.min.js"' in (tmp_path / "page" / "view.js").read_text()


def test_the_chromium_command_and_its_console_lines(shot: ModuleType, tmp_path: pathlib.Path) -> None:
    cmd = shot.chromium_command("/usr/bin/chromium", "http://127.0.0.1:1/index.html", tmp_path / "a.png", (640, 320),
                                tmp_path / "profile")
    assert cmd[:2] == ["/usr/bin/chromium", "--headless=new"] and cmd[-1] == "http://127.0.0.1:1/index.html"
    assert f"--screenshot={tmp_path / 'a.png'}" in cmd and "--window-size=640,320" in cmd
    assert "--use-angle=swiftshader" in cmd
    shell = shot.chromium_command("/opt/chromium-headless-shell", "u", tmp_path / "a.png", (640, 320), tmp_path)
    assert shell[1] == "--headless"  # the headless shell has only the one mode
    log = ('[1218/163755.1:INFO:CONSOLE(171)] "autochem-view: drew 3 entities (0 without a frame), 1 frames, 1 labels", '
           'source: http://127.0.0.1:1/view.js (171)\n[1218/163755.2:WARNING:other] something else')
    assert shot.page_log(log) == ["autochem-view: drew 3 entities (0 without a frame), 1 frames, 1 labels"]


def run_script(*args: str, timeout_s: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout_s)


def test_bad_input_is_named(tiny: pathlib.Path, tmp_path: pathlib.Path) -> None:
    png = tmp_path / "view.png"
    empty = write_recording(tmp_path / "empty.mcap", [])
    r = run_script(str(empty), "--out", str(png))
    assert r.returncode == 1 and "was the viz service running?" in r.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a recording" * 4)
    r = run_script(str(junk), "--out", str(png))
    assert r.returncode == 1 and "cannot read it: InvalidMagic" in r.stderr and "Traceback" not in r.stderr
    r = run_script(str(tmp_path / "missing.mcap"), "--out", str(png))
    assert r.returncode == 1 and "cannot read it: FileNotFoundError" in r.stderr
    r = run_script(str(tiny), "--out", str(png), "--chromium", str(tmp_path / "no-such-browser"))
    assert r.returncode == 3 and "no browser" in r.stderr and "apt-get install chromium" in r.stderr
    r = run_script(str(tiny), "--out", str(png), "--size", "10x10")
    assert r.returncode == 2 and "200..8000 px" in r.stderr
    assert not png.exists()


CHROMIUM_MISSING = "no Chromium binary on PATH (apt-get install chromium); scripts/setup.sh does not install one"


def chromium() -> str | None:
    """The binary the script would use (its own look-up), or None."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        found: str | None = importlib.import_module("screenshot_view").find_chromium(None)
        return found
    finally:
        sys.path.remove(str(REPO / "scripts"))


@pytest.mark.skipif(chromium() is None, reason=CHROMIUM_MISSING)
def test_headless_chromium_draws_the_scene_and_the_image(tiny: pathlib.Path, tmp_path: pathlib.Path) -> None:
    png = tmp_path / "view.png"
    r = run_script(str(tiny), "--out", str(png), "--at-s", "0.5", "--size", "800x400", "--page-dir",
                   str(tmp_path / "page"), "--timeout-s", "150")
    assert r.returncode == 0, r.stderr
    # the page placed the red cube and the labelled beaker through their frames, and not the entity
    # whose frame no transform names
    assert "drew 2 entities (1 without a frame), 1 frames, 1 labels; not drawn: none" in r.stderr
    img = cv2.imread(str(png))
    assert img is not None and img.shape[:2] == (400, 800)
    bar = 27  # the panels' title bars
    image_w = int(round(min(0.45 * 800, (400 - bar) * 40 / 30)))  # the camera panel: at most 45 % of the width
    scene = img[bar:, : 800 - image_w - 1]
    b, g, r_ = (int(v) for v in scene[scene.shape[0] // 2, scene.shape[1] // 2])
    assert r_ > 120 and g < 60 and b < 60, (b, g, r_)  # the red cube at the camera's target, lit
    # the green camera image, letterboxed to the panel's width and centred in its height
    half = int(image_w * 30 / 40) // 2 - 5
    middle = bar + (400 - bar) // 2
    photo = img[middle - half: middle + half, 800 - image_w + 5: -5]
    assert (np.abs(photo.astype(int) - (0, 255, 0)).max(axis=2) < 10).mean() > 0.99
