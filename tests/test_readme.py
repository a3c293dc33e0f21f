"""Every command the README shows is run here, against a system started from compose.yaml."""

from __future__ import annotations

import json
import os
import pathlib
import re
import shlex
import shutil
import subprocess
import sys
import time

import pytest

from services.launcher import COMPOSE, Launcher
from tests.conftest import free_port

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"
# the command-line tool is installed beside this interpreter (the venv's bin), on PATH or not
ZENOH = shutil.which("zenoh") or shutil.which("zenoh", path=str(pathlib.Path(sys.executable).parent)) or "zenoh"


def readme_lines(prefix: str) -> list[str]:
    """Lines inside ```bash blocks that start with ``prefix``."""
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    return [ln.strip() for b in blocks for ln in b.splitlines() if ln.strip().startswith(prefix)]


def test_readme_names_the_two_commands() -> None:
    lines = readme_lines("make ")
    assert [ln.split()[1] for ln in lines] == ["demo", "test"]
    assert (README.parent / ".ci" / "run").read_text().strip().endswith("make test")


@pytest.mark.skipif(not readme_lines("zenoh "), reason="README shows no zenoh lines")
def test_readme_zenoh_cli_lines_work(tmp_path: pathlib.Path) -> None:
    port = free_port()
    lines = [ln.replace("7447", str(port)) for ln in readme_lines("zenoh ")]
    assert len(lines) == 5
    with Launcher(COMPOSE, port=port, only=["heartbeat"], echo=False, data_dir=tmp_path) as up:
        up.wait_all_healthy()
        out: list[str] = []
        for ln in lines:
            argv = shlex.split(ln)
            argv[0] = ZENOH
            if "subscribe" in argv:
                p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                time.sleep(3.0)  # the heartbeat beats at 1 Hz
                p.terminate()
                stdout, _ = p.communicate(timeout=10)
                out.append(stdout)
                continue
            r = subprocess.run(argv, capture_output=True, text=True, timeout=30)
            assert r.returncode == 0, f"{ln}\n{r.stderr}"
            out.append(r.stdout)
        echo, ping, _put, alive, sub = out
        assert json.loads(echo.strip())["text"] == "hi hi hi "
        assert [json.loads(x)["service"] for x in ping.strip().splitlines()] == ["heartbeat"]
        assert "lab/heartbeat/alive" in alive
        assert '"seq"' in sub
        ps = subprocess.run([sys.executable, "-m", "services", "--port", str(port), "ps"], capture_output=True,
                            text=True, timeout=30)
        assert ps.stdout.split() == ["heartbeat"]
        bad_argv = lines[0].split(" -v ")[0].split() + ["-v", '{"text": 5}', "--decoder", "json"]
        bad_argv[0] = ZENOH
        bad = subprocess.run(bad_argv, capture_output=True, text=True, timeout=30)
        assert '"code":"validation"' in bad.stderr and '"field":"text"' in bad.stderr


def test_readme_recorder_lines_work(tmp_path: pathlib.Path) -> None:
    port = free_port()
    lines = readme_lines("python -m recorder ")
    assert [ln.split()[3] for ln in lines] == ["record", "info", "cat", "play", "recover"]
    env = dict(os.environ, AUTOCHEM_ZENOH_ENDPOINT=f"tcp/127.0.0.1:{port}")
    with Launcher(COMPOSE, port=port, only=["heartbeat"], echo=False, data_dir=tmp_path) as up:
        up.wait_all_healthy()
        outs = []
        for ln in lines:
            argv = [sys.executable if a == "python" else a for a in shlex.split(ln)]
            r = subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env)
            assert r.returncode == 0, f"{ln}\n{r.stdout}\n{r.stderr}"
            outs.append(r.stdout)
    _, info, cat, _, _ = outs
    assert "lab/heartbeat/state/beat" in info and "Heartbeat@1" in info
    cat_lines = [json.loads(x) for x in cat.strip().splitlines()]
    assert len(cat_lines) == 3 and all(c["key"].startswith("lab/heartbeat/") for c in cat_lines)
    assert (tmp_path / "fixed.mcap").stat().st_size > 0
