"""Bad input gets a clear one-line error and a distinct exit code, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from recorder.mcapio import McapSink
from tests.recorder.conftest import cli


@pytest.fixture()
def good(tmp_path: Path) -> Path:
    p = tmp_path / "good.mcap"
    sink = McapSink(str(p), root="lab")
    sink.write("lab/test/a", "application/json", b'{"a": 1}', None, 1_000)
    sink.close()
    return p


def _check(r: object, code: int, *needles: str) -> None:
    rc, err = r.returncode, r.stderr  # type: ignore[attr-defined]
    assert rc == code, (rc, err)
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


def test_missing_and_non_mcap_files(tmp_path: Path) -> None:
    missing = str(tmp_path / "nope.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file\n" * 10)
    for cmd in (["info"], ["cat"], ["play", "--prefix", "replay"], ["recover"]):
        tail = [str(tmp_path / "out.mcap")] if cmd == ["recover"] else []
        _check(cli(cmd[0], missing, *cmd[1:], *tail), 1, "no such file")
        _check(cli(cmd[0], str(junk), *cmd[1:], *tail), 1, "not an MCAP file")
    _check(cli("info", str(tmp_path)), 1, "is a directory")
    assert not (tmp_path / "out.mcap").exists()


def test_bad_remap_prefix_and_filters(good: Path) -> None:
    for args, needle in [(["--remap", "nope"], "expected FROM=TO"), (["--remap", "lab/*=x"], "without wildcards"),
                         (["--remap", "=x"], "FROM is empty"), (["--prefix", "a//b"], "not a valid Zenoh key"),
                         (["--prefix", "replay", "--include", "lab/**/**/x$"], "--include")]:
        _check(cli("play", str(good), *args), 2, needle)
    _check(cli("play", str(good), "--prefix", "replay", "--rate", "0"), 2, "--rate")  # argparse's own error
    _check(cli("cat", str(good), "--exclude", "lab//x"), 2, "--exclude 'lab//x'")


def test_record_refuses_to_overwrite_and_reports_a_missing_router(good: Path, tmp_path: Path) -> None:
    before = good.read_bytes()
    _check(cli("record", "--out", str(good), "--duration", "1"), 2, "exists; pass --force")
    assert good.read_bytes() == before
    out = tmp_path / "new.mcap"
    r = cli("record", "--out", str(out), "--duration", "1", endpoint="tcp/127.0.0.1:9",
            extra_env={"AUTOCHEM_CONNECT_TIMEOUT_S": "1"})
    _check(r, 3, "no Zenoh router answered at tcp/127.0.0.1:9")
    assert not out.exists()  # no empty file left behind
    _check(cli("record", "--out", str(out), "--include", "lab/#"), 2, "--include 'lab/#'")
    r = cli("play", str(good), "--prefix", "replay", extra_env={"AUTOCHEM_CONNECT_TIMEOUT_S": "1"})
    _check(r, 3, "no Zenoh router answered")
    r = cli("record", "--out", str(out), extra_env={"AUTOCHEM_ZENOH_MODE": "sideways"})
    _check(r, 2, "AUTOCHEM_ZENOH_MODE")


def test_a_truncated_file_is_reported_with_the_recover_hint(tmp_path: Path) -> None:
    p = tmp_path / "cut.mcap"
    sink = McapSink(str(p), root="lab")
    for i in range(5):
        sink.write("lab/test/a", "application/json", b'{"i": %d}' % i, None, 1_000 + i)
    sink.flush()
    size = sink.size_bytes()
    sink.write("lab/test/a", "application/json", b'{"i": 5}', None, 1_006)
    sink.close()
    p.write_bytes(p.read_bytes()[: size + 20])
    r = cli("info", str(p))
    assert r.returncode == 1 and "TRUNCATED" in r.stdout and "python -m recorder recover" in r.stdout
    assert "messages:  5" in r.stdout
    r = cli("cat", str(p))
    _check(r, 1, "truncated", "recover")
    assert len(r.stdout.splitlines()) == 5
