"""Every command the README shows is run here: each line of its ```bash blocks, on a free port."""

from __future__ import annotations

import asyncio
import json
import os
import pathlib
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import pytest
import websockets

from schemas.executive import PROGRESS
from services.launcher import COMPOSE, Launcher
from services.runtime.bus import Bus
from services.runtime.config import LOCAL_CERTS_DIR, BusConfig, TlsIdentity
from tests.conftest import free_port

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"
# the command-line tool is installed beside this interpreter (the venv's bin), on PATH or not
ZENOH = shutil.which("zenoh") or shutil.which("zenoh", path=str(pathlib.Path(sys.executable).parent)) or "zenoh"
# the kinds of line the README may show, each run by one of the tests below
# zenoh-cli is a Python program: unbuffered, a subscriber's lines arrive as they are received
UNBUFFERED = dict(os.environ, PYTHONUNBUFFERED="1")
KINDS = ("make ", "zenoh ", "autochem ", "python -m recorder ", "python -m services.sim.snapshot ",
         "python -m services.viewer")


def readme_lines(prefix: str = "") -> list[str]:
    """Lines inside ```bash blocks that start with ``prefix``."""
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    return [ln.strip() for b in blocks for ln in b.splitlines() if ln.strip().startswith(prefix)]


def zenoh_argv(line: str, port: int) -> list[str]:
    argv = shlex.split(line.replace("7447", str(port)))
    argv[0] = ZENOH
    return argv


def python_argv(line: str, port: int | None = None) -> list[str]:
    """A ``python ...`` or ``autochem ...`` line as this interpreter runs it (``autochem`` is the
    console script of ``python -m services``), on ``port`` when given."""
    argv = shlex.split(line)
    argv = [sys.executable, "-m", "services", *argv[1:]] if argv[0] == "autochem" else \
        [sys.executable if a == "python" else a for a in argv]
    return argv + ["--port", str(port)] if port is not None else argv


def test_every_readme_command_is_of_a_kind_these_tests_run() -> None:
    lines = readme_lines()
    assert lines
    strays = [ln for ln in lines if not ln.startswith(KINDS)]
    assert not strays, f"README lines no test runs: {strays}"


def test_readme_is_a_short_guide() -> None:
    assert len(README.read_text().splitlines()) <= 250


def test_readme_names_the_two_commands() -> None:
    lines = readme_lines("make ")
    assert [ln.split()[1] for ln in lines] == ["demo", "test"]
    assert (README.parent / ".ci" / "run").read_text().strip().endswith("make test")


def test_readme_heartbeat_lines_work(tmp_path: pathlib.Path) -> None:
    port = free_port()
    lines = [ln for ln in readme_lines("zenoh ") if "lab/executive" not in ln]
    assert len(lines) == 5
    # the launcher keeps this system's certificates in tmp_path/certs: the README's certs/ from there
    with Launcher(COMPOSE, port=port, only=["heartbeat"], echo=False, data_dir=tmp_path) as up:
        up.wait_all_healthy()
        out: list[str] = []
        for ln in lines:
            argv = zenoh_argv(ln, port)
            if "subscribe" in argv:
                p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=UNBUFFERED,
                                     cwd=tmp_path)
                beats = Output(p)
                assert beats.wait(lambda text: '"seq"' in text, timeout_s=30), beats.text  # it beats at 1 Hz
                p.terminate()
                p.wait(timeout=10)
                out.append(beats.text)
                continue
            r = subprocess.run(argv, capture_output=True, text=True, timeout=30, cwd=tmp_path)
            assert r.returncode == 0, f"{ln}\n{r.stderr}"
            out.append(r.stdout)
        echo, ping, _put, alive, sub = out
        assert json.loads(echo.strip())["text"] == "hi hi hi "
        assert [json.loads(x)["service"] for x in ping.strip().splitlines()] == ["heartbeat"]
        assert "lab/heartbeat/alive" in alive
        assert '"seq"' in sub
        ps = subprocess.run([sys.executable, "-m", "services", "ps", "--port", str(port)], capture_output=True,
                            text=True, timeout=30, env=dict(os.environ, AUTOCHEM_CERTS_DIR=str(tmp_path / "certs")))
        assert ps.stdout.split() == ["heartbeat"]
        bad_argv = zenoh_argv(lines[0].split(" -v ")[0], port) + ["-v", '{"text": 5}', "--decoder", "json"]
        bad = subprocess.run(bad_argv, capture_output=True, text=True, timeout=30, cwd=tmp_path)
        assert '"code":"validation"' in bad.stderr and '"field":"text"' in bad.stderr


def test_readme_recorder_lines_work(tmp_path: pathlib.Path) -> None:
    port = free_port()
    lines = readme_lines("python -m recorder ")
    assert [ln.split()[3] for ln in lines] == ["record", "info", "cat", "play", "recover"]
    env = dict(os.environ, AUTOCHEM_ZENOH_ENDPOINT=f"tls/127.0.0.1:{port}", AUTOCHEM_CERTS_DIR=str(tmp_path / "certs"))
    with Launcher(COMPOSE, port=port, only=["heartbeat"], echo=False, data_dir=tmp_path) as up:
        up.wait_all_healthy()
        outs = []
        for ln in lines:
            r = subprocess.run(python_argv(ln), capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env)
            assert r.returncode == 0, f"{ln}\n{r.stdout}\n{r.stderr}"
            outs.append(r.stdout)
    _, info, cat, _, _ = outs
    assert "lab/heartbeat/state/beat" in info and "Heartbeat@1" in info
    cat_lines = [json.loads(x) for x in cat.strip().splitlines()]
    assert len(cat_lines) == 3 and all(c["key"].startswith("lab/heartbeat/") for c in cat_lines)
    assert (tmp_path / "fixed.mcap").stat().st_size > 0


def test_readme_snapshot_line_renders_both_cameras(tmp_path: pathlib.Path) -> None:
    (line,) = readme_lines("python -m services.sim.snapshot ")
    r = subprocess.run(python_argv(line), capture_output=True, text=True, timeout=180, cwd=tmp_path,
                       env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")))
    assert r.returncode == 0, r.stderr
    for cam in ("cam1", "cam2"):
        png = (tmp_path / "out" / "img" / f"{cam}.png").read_bytes()
        assert png.startswith(b"\x89PNG") and len(png) > 10_000
    calib = json.loads((tmp_path / "out" / "camera_calibration.json").read_text())
    assert calib == json.loads((README.parent / "models" / "camera_calibration.json").read_text())


@pytest.mark.parametrize("form", ["readme", "autochem view"])
def test_readme_viewer_line_serves_the_foxglove_websocket_protocol(form: str, tmp_path: pathlib.Path) -> None:
    # the README's line with the system's endpoint and the viewer's certificate set, and
    # ``autochem view``, which joins the system on --port by itself, as the viewer
    (line,) = readme_lines("python -m services.viewer")
    port, ws_port = free_port(), free_port()

    async def hello() -> list[str]:
        async with websockets.connect(f"ws://127.0.0.1:{ws_port}", subprotocols=["foxglove.sdk.v1"]) as ws:
            first, second = json.loads(await ws.recv()), json.loads(await ws.recv())
            return [first["op"], second["op"], *sorted(c["topic"] for c in second.get("channels", []))]

    with Launcher(COMPOSE, port=port, only=["heartbeat"], echo=False, data_dir=tmp_path) as up:
        up.wait_all_healthy()
        # the viewer joins the system as the read-only viewer identity, over mutual TLS
        if form == "readme":
            env = dict(os.environ, AUTOCHEM_ZENOH_ENDPOINT=f"tls/127.0.0.1:{port}",
                       AUTOCHEM_CERTS_DIR=str(up.certs_dir()), AUTOCHEM_IDENTITY="viewer", PYTHONUNBUFFERED="1")
            argv = python_argv(line, ws_port)
        else:
            env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")}
            env.update(AUTOCHEM_CERTS_DIR=str(up.certs_dir()), PYTHONUNBUFFERED="1")
            argv = python_argv(f"autochem view --port {port} --ws-port {ws_port}")
        p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        out = Output(p)
        try:
            assert out.wait(lambda text: f"viewer on ws://127.0.0.1:{ws_port}" in text, timeout_s=60), out.text
            ops = asyncio.run(asyncio.wait_for(hello(), 30))
        finally:
            p.send_signal(signal.SIGINT)
            rc = p.wait(timeout=30)
    assert ops[:2] == ["serverInfo", "advertise"] and "lab/viz/state/tf" in ops and "lab/viz/state/scene" in ops
    assert rc == 0, out.text


class Output:
    """Everything a subprocess prints on stdout, read on a thread of its own, with a wait for a condition."""

    def __init__(self, p: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._pump, args=(p,), daemon=True)
        self._thread.start()

    def _pump(self, p: subprocess.Popen[str]) -> None:
        assert p.stdout is not None
        for ln in p.stdout:
            with self._changed:
                self.lines.append(ln)
                self._changed.notify_all()

    @property
    def text(self) -> str:
        with self._changed:
            return "".join(self.lines)

    def wait(self, done: Callable[[str], bool], timeout_s: float) -> bool:
        """True once ``done(text)`` holds, False after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not done("".join(self.lines)):
                left = deadline - time.monotonic()
                if left <= 0 or not self._thread.is_alive():  # out of time, or the process closed its output
                    return False
                self._changed.wait(min(left, 1.0))
        return True


@pytest.fixture
def system_up() -> Iterator[tuple[int, subprocess.Popen[str], Output]]:
    """The README's ``autochem up`` line, on a free port; stopped with Ctrl-C (SIGINT)."""
    (line,) = [ln for ln in readme_lines("autochem ") if ln.split()[1] == "up"]
    port = free_port()
    p = subprocess.Popen(python_argv(line, port), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = Output(p)
    try:
        healthy = out.wait(lambda text: "services healthy" in text or p.poll() is not None, timeout_s=240)
        assert healthy and p.poll() is None, "the system did not become healthy:\n" + "".join(out.lines[-40:])
        yield port, p, out
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


@pytest.mark.timeout(600)  # the whole system's start-up (up to 240 s on a busy machine), a run and a cancel
def test_readme_runs_a_sentence_from_the_command_line(system_up: tuple[int, subprocess.Popen[str], Output]) -> None:
    port, up, up_out = system_up
    executive = [ln for ln in readme_lines("zenoh ") if "lab/executive" in ln]
    subscribe, run, report, cancel = executive
    # `python -m services up` keeps its certificates in the project's certs/, where the README's lines look
    sub = subprocess.Popen(zenoh_argv(subscribe, port), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env=UNBUFFERED, cwd=README.parent)
    events = Output(sub)
    try:
        _wait_until_listening(port, events)
        r = subprocess.run(zenoh_argv(run, port), capture_output=True, text=True, timeout=30, cwd=README.parent)
        assert r.returncode == 0, r.stderr
        run_id = json.loads(r.stdout.strip())["run_id"]
        # the subscriber sees the run's events: its progress, phase after phase (or its end)
        assert events.wait(lambda text: any(e.get("run_id") == run_id for e in _events(text)), timeout_s=120), \
            events.text
        got = subprocess.run(zenoh_argv(report.replace("RUN_ID", run_id), port), capture_output=True, text=True,
                             timeout=30, cwd=README.parent)
        assert got.returncode == 0, got.stderr
        so_far = json.loads(got.stdout.strip())
        sentence = json.loads(shlex.split(run)[-3])["text"]
        assert so_far["run_id"] == run_id and so_far["text"] == sentence
        stopped = subprocess.run(zenoh_argv(cancel.replace("RUN_ID", run_id), port), capture_output=True, text=True,
                                 timeout=30, cwd=README.parent)
        assert stopped.returncode == 0, stopped.stderr
        reply = json.loads(stopped.stdout.strip())
        assert reply["run_id"] == run_id
        assert events.wait(lambda text: _final_report(text, run_id) is not None, timeout_s=180), events.text
        final = _final_report(events.text, run_id)
        assert final is not None
        if reply["cancelled"]:
            assert final["status"] == "cancelled"
        else:  # the run had ended before the cancel reached it
            assert final["status"] in ("succeeded", "failed")
    finally:
        sub.terminate()
        sub.wait(timeout=10)
    # the README's autochem run line, cut short by --timeout: its progress, its report, its exit code
    (run_line,) = readme_lines("autochem run ")
    ran = subprocess.run(python_argv(run_line, port) + ["--timeout", "20"], capture_output=True, text=True, timeout=150)
    assert "protocol: generate" in ran.stderr, ran.stderr
    assert (ran.returncode, ran.stdout.split()[0]) in ((0, "succeeded"), (1, "failed"), (1, "cancelled")), \
        (ran.returncode, ran.stdout, ran.stderr)
    if ran.returncode:
        assert ran.stderr.strip().splitlines()[-1].startswith("autochem run: "), ran.stderr
    (ps_line,) = [ln for ln in readme_lines("autochem ") if ln.split()[1] == "ps"]
    ps = subprocess.run(python_argv(ps_line, port), capture_output=True, text=True, timeout=30)
    assert ps.returncode == 0, ps.stderr
    assert {"executive", "llm", "planner", "perception", "skills", "sim"} <= set(ps.stdout.split())
    up.send_signal(signal.SIGINT)
    assert up.wait(timeout=60) == 0, "".join(up_out.lines[-40:])


def _wait_until_listening(port: int, events: Output) -> None:
    """Put a probe on a key under the subscriber's ``lab/executive/event/**`` until it prints it: from
    then on it receives what the executive publishes there (the recorder matches every publisher, so a
    publisher's matching status cannot tell). Only the executive may publish there: the probe does so
    with its certificate, on one of its keys."""
    tls = TlsIdentity("executive", LOCAL_CERTS_DIR)
    with Bus.open(BusConfig(service="readme-test", endpoint=f"tls/127.0.0.1:{port}", tls=tls)) as bus:
        deadline = time.monotonic() + 60
        while not events.wait(lambda text: PROBE in text, timeout_s=0.5):
            assert time.monotonic() < deadline, "the zenoh subscriber never printed the probe"
            bus.session.put(PROGRESS.key(), json.dumps({PROBE: True}))


PROBE = "readme_probe"


def _events(text: str) -> list[dict[str, object]]:
    """The JSON objects among the lines a ``zenoh subscribe --decoder json`` printed."""
    out = []
    for ln in text.splitlines():
        try:
            value = json.loads(ln)
        except json.JSONDecodeError:
            continue
        if isinstance(value, dict):
            out.append(value)
    return out


def _final_report(text: str, run_id: str) -> dict[str, object] | None:
    for e in _events(text):
        if e.get("run_id") == run_id and "steps" in e and e.get("status") != "running":
            return e
    return None
