"""compose.yaml is the one list of services: it parses, its commands exist, and the launcher runs it."""

from __future__ import annotations

import importlib.util
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from schemas.base import EchoRequest, Ping
from schemas.keys import HEARTBEAT_ECHO, ping_route
from services.launcher import COMPOSE, ComposeError, Launcher, LocalRewrite, load_compose, start_order
from services.runtime.bus import Bus
from tests.conftest import free_port


def test_compose_parses_and_every_command_exists() -> None:
    specs = load_compose(COMPOSE)
    assert "router" in specs and specs["router"].healthcheck is not None
    for name, spec in specs.items():
        assert spec.command[:2] == ("python", "-m"), f"{name}: command should be python -m <module>"
        module = spec.command[2]
        assert importlib.util.find_spec(module) is not None, f"{name}: module {module} does not exist"
        assert spec.healthcheck is not None, f"{name} has no healthcheck"
        probe = spec.healthcheck.test
        assert probe[:3] == ("python", "-m", "services.probe") and probe[3] == name
        assert spec.restart == "unless-stopped"
        if name != "router":
            assert spec.environment["AUTOCHEM_ZENOH_ENDPOINT"] == "tls/router:7447"
            assert spec.environment["AUTOCHEM_CERTS_DIR"] == "/certs" and ("./certs", "/certs") in spec.volumes
            assert spec.depends_on.get("router") == "service_healthy"
            assert set(spec.depends_on.values()) == {"service_healthy"}
    assert start_order(specs)[0] == "router"


def test_dockerfile_copies_every_package_compose_runs() -> None:
    dockerfile = (COMPOSE.parent / "Dockerfile").read_text()
    for spec in load_compose(COMPOSE).values():
        top = spec.command[2].split(".")[0]
        assert f"COPY {top} ./{top}" in dockerfile, f"Dockerfile does not copy {top}/"


def test_local_rewrite_of_endpoints_volumes_and_python(tmp_path: pathlib.Path) -> None:
    rw = LocalRewrite(frozenset({"router", "sim"}), {7447: 17000}, (("/data", str(tmp_path)),))
    assert rw.value("tcp/router:7447") == "tcp/127.0.0.1:17000"
    assert rw.value("tcp/0.0.0.0:7447") == "tcp/127.0.0.1:17000"
    assert rw.value("tcp/sim:9000") == "tcp/127.0.0.1:9000"
    assert rw.value("tcp/example.org:7447") == "tcp/example.org:17000"
    assert rw.value("/data/x.mcap") == f"{tmp_path}/x.mcap"
    assert rw.value("/database") == "/database"
    published = LocalRewrite(frozenset({"router"}), {7447: 17000}, (), publish_host="0.0.0.0")
    assert published.value("tls/0.0.0.0:7447") == "tls/0.0.0.0:17000"
    assert published.value("tls/router:7447") == "tls/127.0.0.1:17000"
    assert rw.command(["python", "-m", "recorder", "--out", "/data/a.mcap"]) == [
        sys.executable, "-m", "recorder", "--out", f"{tmp_path}/a.mcap"]


def test_bad_compose_files_are_named_errors(tmp_path: pathlib.Path) -> None:
    f = tmp_path / "compose.yaml"
    f.write_text("services:\n  a:\n    command: [python, -m, x]\n    depends_on: [b]\n")
    with pytest.raises(ComposeError, match="a depends on unknown service 'b'"):
        load_compose(f)
    f.write_text("services:\n  a:\n    command: [python]\n    depends_on: [b]\n  b:\n    command: [python]\n"
                 "    depends_on: [a]\n")
    with pytest.raises(ComposeError, match="dependency cycle"):
        start_order(load_compose(f))
    f.write_text("services:\n  a:\n    image: x\n")
    with pytest.raises(ComposeError, match="services.a: no command"):
        load_compose(f)
    with pytest.raises(ComposeError, match="unknown service"):
        Launcher(COMPOSE, only=["nonexistent"])


def test_launcher_runs_compose_services_as_processes(tmp_path: pathlib.Path) -> None:
    port = free_port()
    with Launcher(COMPOSE, port=port, only=["heartbeat"], echo=False, data_dir=tmp_path) as up:
        assert up.order == ["router", "heartbeat"]
        up.wait_all_healthy()
        with Bus.open(up.bus_config("executive")) as bus:
            assert bus.call(ping_route("heartbeat"), Ping()).service == "heartbeat"
            assert bus.call(HEARTBEAT_ECHO, EchoRequest(text="x", repeat=2)).text == "xx"
            assert bus.alive_services() == ["heartbeat"]
        codes = up.stop()
    assert codes == {"router": 0, "heartbeat": 0}


def test_up_command_stops_cleanly_on_ctrl_c() -> None:
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "services", "--port", str(port), "up", "--only", "heartbeat"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ))
    assert p.stdout is not None
    lines: list[str] = []
    deadline = time.monotonic() + 60
    for line in p.stdout:
        lines.append(line)
        if "services healthy" in line or time.monotonic() > deadline:
            break
    assert any("2 services healthy (router, heartbeat)" in x for x in lines), "".join(lines)
    p.send_signal(signal.SIGINT)
    rest, _ = p.communicate(timeout=30)
    assert p.returncode == 0, rest
    assert "stopped router=0, heartbeat=0" in rest


def _children(pid: int) -> list[int]:
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _running(pid: int) -> bool:
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its parent (here init) has not reaped it yet


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the kernel's parent-death signal is Linux's")
def test_a_killed_launcher_leaves_no_service_running() -> None:
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "services", "--port", str(port), "up", "--only", "heartbeat"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ))
    assert p.stdout is not None
    deadline = time.monotonic() + 60
    for line in p.stdout:
        if "services healthy" in line or time.monotonic() > deadline:
            break
    kids = _children(p.pid)
    assert len(kids) == 2, kids  # router, heartbeat
    p.kill()  # SIGKILL: no handler runs, the launcher cannot stop anything itself
    p.wait(timeout=10)
    deadline = time.monotonic() + 20
    while any(_running(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [k for k in kids if _running(k)]
