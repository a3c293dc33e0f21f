"""The wording check (scripts/check_wording.py, run by `make lint`) finds what it must and nothing else."""

from __future__ import annotations

import pathlib
import subprocess
import sys

SCRIPT = pathlib.Path(__file__).resolve().parent.parent / "scripts" / "check_wording.py"
WORD = "sess" + "ion"  # spelled in parts so that this file passes the check itself


def check(*files: pathlib.Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, files)], capture_output=True, text=True, timeout=60)


def test_a_numbered_development_session_is_named_with_its_line(tmp_path: pathlib.Path) -> None:
    bad = tmp_path / "notes.py"
    bad.write_text(f"x = 1\n# measured in {WORD} 7 on two cores\n")
    r = check(bad)
    assert r.returncode == 1
    assert f"notes.py:2: # measured in {WORD} 7" in r.stdout


def test_sessions_as_a_whole_are_found_too(tmp_path: pathlib.Path) -> None:
    bad = tmp_path / "README.md"
    bad.write_text(f"Figures measured over these {WORD}s.\n")
    assert check(bad).returncode == 1


def test_the_zenoh_session_api_is_not_a_mention(tmp_path: pathlib.Path) -> None:
    ok = tmp_path / "bus.py"
    ok.write_text("import zenoh\n\nsession = zenoh.open(cfg)  # one Zenoh Session per process\nsession.close()\n")
    r = check(ok)
    assert r.returncode == 0, r.stdout


def test_the_repository_itself_passes() -> None:
    r = check()
    assert r.returncode == 0, r.stdout
