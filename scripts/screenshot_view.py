"""Screenshot a recording's lab in a browser: its Foxglove messages drawn by three.js in headless Chromium.

    python scripts/screenshot_view.py run.mcap --out docs/img/viz_browser.png
    python scripts/screenshot_view.py run.mcap --out view.png --at-s 12.5 --camera cam2
    python scripts/screenshot_view.py run.mcap --out view.png --page-dir out/page   # keep the page

It reads the file with the ``mcap`` library (``render_view.read``: the latest transform of each frame
on ``lab/viz/state/tf``, the live entities of ``robot``, ``scene`` and ``plan``, and the camera's
latest ``foxglove.CompressedImage``, at ``--at-s`` seconds after the first viz message, default the
end), writes them as ``view.json`` beside the static page of ``scripts/view_page/`` (one
``foxglove.FrameTransforms``, one ``foxglove.SceneUpdate`` per topic, the image message), serves that
folder on a free loopback port and has headless Chromium screenshot it with software WebGL
(SwiftShader). The page, not this script, walks the transform tree and draws each entity, as a
Foxglove 3D panel does; it logs what it drew, which this script prints. Chromium is not a Python
package: ``apt-get install chromium`` (Debian), or name a binary with ``--chromium``.
Exit codes: 0 written, 1 the file cannot be read or lacks the channels, 2 bad usage, 3 no Chromium, or it
drew nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import http.server
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from typing import Any

from mcap.exceptions import McapError
from render_view import ROOT_FRAME, SCENES, read

PAGE_DIR = pathlib.Path(__file__).resolve().parent / "view_page"
PAGE_FILES = ("index.html", "view.js", "three.module.min.js", "three.LICENSE")
BROWSERS = ("chromium", "chromium-browser", "chromium-headless-shell", "google-chrome")
CONSOLE_PREFIX = "autochem-view:"
# from above and beyond the grid (x 1.75 m), looking back over it at the arm (m, in base)
EYE_M, TARGET_M, FOV_DEG = (1.75, -0.55, 1.35), (0.3, 0.0, 0.15), 40.0
Json = dict[str, Any]


def page_view(tfs: dict[str, Json], entities: dict[str, dict[str, Json]], image: Json | None, t_used: float, *,
              camera_topic: str, title: str, eye: tuple[float, float, float] = EYE_M,
              target: tuple[float, float, float] = TARGET_M, size: tuple[int, int] = (1400, 560)) -> Json:
    """The page's ``view.json``: the recorded messages as the panels hold them at one moment.

    ``tf`` is one foxglove.FrameTransforms of the latest transform per child frame; ``scenes`` one
    foxglove.SceneUpdate per scene topic with its live entities (deletions already applied, so none
    listed); ``image`` the camera's CompressedImage message as recorded (base64 data), or None."""
    return {
        "title": f"{title} at {t_used:.1f} s",
        "time_s": t_used,
        "root_frame": ROOT_FRAME,
        "tf": {"transforms": [tfs[k] for k in sorted(tfs)]},
        "scenes": {topic: {"deletions": [], "entities": [entities[topic][k] for k in sorted(entities[topic])]}
                   for topic in SCENES},
        "image": None if image is None else {"topic": camera_topic, "message": image},
        "camera": {"eye": list(eye), "target": list(target), "fov_deg": FOV_DEG},
        "size": list(size),
    }


def write_page(view: Json, folder: pathlib.Path) -> None:
    """Copy the static page into ``folder`` and write ``view.json`` beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in PAGE_FILES:
        shutil.copyfile(PAGE_DIR / name, folder / name)
    (folder / "view.json").write_text(json.dumps(view))


def find_chromium(given: str | None) -> str | None:
    """The browser binary: ``given`` (a path or a name on PATH), else the first of ``BROWSERS`` on PATH."""
    if given:
        return shutil.which(given)
    return next((path for name in BROWSERS if (path := shutil.which(name))), None)


def chromium_command(binary: str, url: str, png: pathlib.Path, size: tuple[int, int],
                     profile: pathlib.Path) -> list[str]:
    """The headless screenshot command. SwiftShader gives WebGL without a GPU; the virtual time budget
    lets the page's fetch, image decode and render finish before the shot."""
    headless = "--headless" if "headless-shell" in pathlib.Path(binary).name else "--headless=new"
    cmd = [binary, headless, f"--screenshot={png}", f"--window-size={size[0]},{size[1]}", "--hide-scrollbars",
           "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
           f"--user-data-dir={profile}", "--no-first-run", "--no-default-browser-check", "--disable-extensions",
           "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--no-sandbox")  # Chromium refuses to start as root with its sandbox
    return [*cmd, url]


def page_log(stderr: str) -> list[str]:
    """The page's own console lines (``autochem-view: ...``) in Chromium's log."""
    return [line[line.index(CONSOLE_PREFIX):].split('", source:')[0] for line in stderr.splitlines()
            if CONSOLE_PREFIX in line]


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:
        """No access log: the page's requests are not news."""


@contextlib.contextmanager
def serve(folder: pathlib.Path) -> Iterator[str]:
    """Serve ``folder`` on a free port of 127.0.0.1 while in the block; yields the page's URL."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(folder)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/index.html"
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


def screenshot(path: str, out: pathlib.Path, at_s: float | None, camera: str, *, browser: str | None,
               size: tuple[int, int], page_dir: pathlib.Path | None, timeout_s: float) -> int:
    camera_topic = f"lab/viz/state/{camera}"
    try:
        tfs, entities, image, t_used = read(path, at_s, camera_topic)
    except (OSError, McapError, ValueError, KeyError, TypeError) as exc:  # unreadable, or a message not Foxglove's shape
        print(f"{path}: cannot read it: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    if not tfs or not any(entities.values()):
        print(f"{path}: no foxglove.FrameTransforms or SceneUpdate on lab/viz/state/tf, {', '.join(SCENES)} "
              f"(was the viz service running?)", file=sys.stderr)
        return 1
    binary = find_chromium(browser)
    if binary is None:
        print(f"no browser: {browser or ' or '.join(BROWSERS)} not found on PATH "
              "(apt-get install chromium, or --chromium PATH)", file=sys.stderr)
        return 3
    view = page_view(tfs, entities, image, t_used, camera_topic=camera_topic, title=pathlib.Path(path).name,
                     size=size)
    with tempfile.TemporaryDirectory(prefix="autochem-view-") as tmp:
        folder = page_dir or pathlib.Path(tmp) / "page"
        write_page(view, folder)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.unlink(missing_ok=True)
        with serve(folder) as url:
            cmd = chromium_command(binary, url, out.resolve(), size, pathlib.Path(tmp) / "profile")
            try:
                r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            except subprocess.TimeoutExpired:
                print(f"{binary} did not finish within {timeout_s:g} s", file=sys.stderr)
                return 3
    lines = page_log(r.stderr)
    drew = [ln for ln in lines if ln.startswith(f"{CONSOLE_PREFIX} drew ")]
    if r.returncode != 0 or not out.is_file() or not drew:
        tail = "\n".join(r.stderr.splitlines()[-15:])
        print(f"{binary} exited {r.returncode}; screenshot {'written' if out.is_file() else 'missing'}; "
              f"the page said: {lines or 'nothing'}\n{tail}", file=sys.stderr)
        return 3
    beside = "" if image is not None else f"; no image on {camera_topic}"
    print(f"wrote {out}: {drew[-1].removeprefix(CONSOLE_PREFIX + ' ')}; at {t_used:.1f} s{beside}", file=sys.stderr)
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in px, got {text!r}") from None
    if not (200 <= w <= 8000 and 200 <= h <= 8000):
        raise argparse.ArgumentTypeError(f"each side must be 200..8000 px, got {text!r}")
    return w, h


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("mcap", help="a recording holding the lab/viz/* channels")
    p.add_argument("--out", required=True, type=pathlib.Path, help="the PNG to write")
    p.add_argument("--at-s", type=float, help="seconds after the first viz message (default: the end)")
    p.add_argument("--camera", default="cam1", choices=("cam1", "cam2"), help="the camera shown beside (cam1)")
    p.add_argument("--size", type=_size, default=(1400, 560), help="the window, WIDTHxHEIGHT px (1400x560)")
    p.add_argument("--chromium", help=f"the browser binary (default: the first of {', '.join(BROWSERS)} on PATH)")
    p.add_argument("--page-dir", type=pathlib.Path, help="write the page and its view.json here and keep them")
    p.add_argument("--timeout-s", type=float, default=120.0, help="how long Chromium may take (120)")
    args = p.parse_args(argv)
    return screenshot(args.mcap, args.out, args.at_s, args.camera, browser=args.chromium, size=args.size,
                      page_dir=args.page_dir, timeout_s=args.timeout_s)


if __name__ == "__main__":
    sys.exit(main())
