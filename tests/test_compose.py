"""compose.yaml is the one list of services: it parses, its commands exist, and the launcher runs it."""

from __future__ import annotations

import importlib.util
import os
import pathlib
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest
import yaml

from schemas.base import EchoRequest, Ping
from schemas.keys import HEARTBEAT_ECHO, ping_route
from services.compose import COMPOSE, ComposeError, LocalRewrite, interpolate, load_compose, start_order
from services.launcher import Launcher
from services.runtime.bus import Bus
from tests.conftest import free_port

ROOT = COMPOSE.parent
DOCKERFILE = (ROOT / "Dockerfile").read_text()


@pytest.mark.parametrize("profiles", [(), ("gpu",)])
def test_compose_parses_and_every_command_exists(profiles: tuple[str, ...]) -> None:
    specs = load_compose(COMPOSE, profiles=profiles, env={})
    assert "router" in specs and specs["router"].healthcheck is not None
    for name, spec in specs.items():
        assert spec.command[:2] == ("python", "-m"), f"{name}: command should be python -m <module>"
        module = spec.command[2]
        assert importlib.util.find_spec(module) is not None, f"{name}: module {module} does not exist"
        assert spec.healthcheck is not None, f"{name} has no healthcheck"
        probe = spec.healthcheck.test
        # the probe asks the bus service that the command runs (planner-gpu runs the planner)
        assert probe[:3] == ("python", "-m", "services.probe") and probe[3] == module.rsplit(".", 1)[-1]
        assert spec.restart == "unless-stopped"
        if name != "router":
            assert spec.environment["AUTOCHEM_ZENOH_ENDPOINT"] == "tls/router:7447"
            assert spec.environment["AUTOCHEM_CERTS_DIR"] == "/certs" and ("./certs", "/certs") in spec.volumes
            assert spec.depends_on.get("router") == "service_healthy"
            assert set(spec.depends_on.values()) == {"service_healthy"}
    assert start_order(specs)[0] == "router"


def test_dockerfile_copies_every_package_compose_runs() -> None:
    for spec in load_compose(COMPOSE, profiles=("gpu",)).values():
        top = spec.command[2].split(".")[0]
        assert re.search(rf"^COPY (--chown=\S+ )?{top} \./{top}$", DOCKERFILE, re.M), f"Dockerfile does not copy {top}/"


def _instructions() -> list[tuple[str, str]]:
    """The Dockerfile's instructions, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", "\n".join(ln for ln in DOCKERFILE.splitlines() if not ln.lstrip().startswith("#")))
    return [(ln.split()[0].upper(), ln.split(None, 1)[1]) for ln in text.splitlines() if ln.strip()]


def test_dockerfile_pins_its_base_and_installs_dependencies_before_the_sources() -> None:
    ins = _instructions()
    (base,) = [arg for op, arg in ins if op == "FROM"]
    assert re.fullmatch(r"python:3\.11\.\d+-slim-\w+(@sha256:[0-9a-f]{64})?", base), f"base {base!r} is not an exact tag"
    ops = [f"{op} {arg}" for op, arg in ins]
    at = {what: next(i for i, o in enumerate(ops) if re.match(pattern, o)) for what, pattern in {
        "pyproject": r"COPY .*pyproject\.toml", "deps": r"RUN .*pip install -r ", "sources": r"COPY .*services ",
        "project": r"RUN pip install --no-deps \.", "user": r"USER "}.items()}
    assert at["pyproject"] < at["deps"] < at["sources"] < at["project"] < at["user"], at
    # every source COPY comes after the dependency layer
    assert all(i > at["deps"] for i, o in enumerate(ops) if re.match(r"COPY .*(schemas|services|recorder|models) ", o))


def test_the_image_runs_as_a_user_with_the_hosts_ids() -> None:
    ins = _instructions()
    assert ("ARG", "UID=1000") in ins and ("ARG", "GID=1000") in ins
    users = [arg for op, arg in ins if op == "USER"]
    assert users and users[-1] not in ("root", "0"), users
    assert any(op == "RUN" and "useradd --uid \"${UID}\"" in arg for op, arg in ins)
    doc = yaml.safe_load(COMPOSE.read_text())
    for name, svc in doc["services"].items():
        assert set(svc["build"]["args"]) >= {"UID", "GID"}, f"{name} does not pass the host's ids"


def test_dockerignore_keeps_environments_outputs_and_caches_out() -> None:
    ignored = {ln.strip() for ln in (ROOT / ".dockerignore").read_text().splitlines()
               if ln.strip() and not ln.startswith("#")}
    assert {".venv", "recordings", "state", "out", ".git", ".pytest_cache", ".mypy_cache", "**/__pycache__"} <= ignored


def test_the_gpu_profile_reserves_a_gpu_for_the_planner_only_when_asked() -> None:
    doc = yaml.safe_load(COMPOSE.read_text())
    gpu = doc["services"]["planner-gpu"]
    assert gpu["profiles"] == ["gpu"] and gpu["command"] == doc["services"]["planner"]["command"]
    (dev,) = gpu["deploy"]["resources"]["reservations"]["devices"]
    assert dev["capabilities"] == ["gpu"] and dev["count"] == 1
    assert gpu["environment"]["AUTOCHEM_PLANNER_DEVICE"] == "cuda"
    assert "deploy" not in doc["services"]["planner"]  # the default planner runs anywhere
    # the dependents may start without it (compose's required: false), and the launcher leaves it out
    for name in ("skills", "executive"):
        assert doc["services"][name]["depends_on"]["planner-gpu"]["required"] is False
    assert "planner-gpu" not in load_compose(COMPOSE)
    assert "planner-gpu" not in load_compose(COMPOSE)["executive"].depends_on
    assert load_compose(COMPOSE, profiles=("gpu",))["executive"].depends_on["planner-gpu"] == "service_healthy"


def test_nothing_names_a_file_outside_the_repository() -> None:
    for f in ("compose.yaml", "Dockerfile", "README.md", ".dockerignore"):
        text = (ROOT / f).read_text()
        assert not re.search(r"DEPENDENCIES\.md|\.\./|/work/|shared/", text), f"{f} names a file outside the repository"
    # and every relative link of the README is a file of the repository
    for target in re.findall(r"\]\(([^)#\s]+)", (ROOT / "README.md").read_text()):
        if not re.match(r"[a-z]+://", target):
            assert (ROOT / target).exists(), f"README links to {target}, which is not in the repository"


# -- which value wins: the shell's or compose's -------------------------------------------------------

def test_interpolation_follows_compose() -> None:
    env = {"SET": "shell", "EMPTY": ""}
    assert interpolate("${SET:-x}", env) == "shell" and interpolate("${SET-x}", env) == "shell"
    assert interpolate("${UNSET:-x}", env) == "x" and interpolate("${UNSET-x}", env) == "x"
    assert interpolate("${EMPTY:-x}", env) == "x" and interpolate("${EMPTY-x}", env) == ""
    assert interpolate("$SET/${SET}", env) == "shell/shell" and interpolate("$$SET", env) == "$SET"
    assert interpolate("${UNSET}", env) == "" and interpolate("plain", env) == "plain"
    with pytest.raises(ComposeError, match="UNSET is required: say so"):
        interpolate("${UNSET:?say so}", env)


def test_a_variable_set_in_the_shell_wins_over_a_compose_default() -> None:
    specs = load_compose(COMPOSE, env={"AUTOCHEM_BUS_ROOT": "mine", "AUTOCHEM_LOG_LEVEL": "DEBUG",
                                       "AUTOCHEM_ZENOH_ENDPOINT": "tcp/elsewhere:1"})
    for name, spec in specs.items():
        if name == "router":
            continue
        assert spec.environment["AUTOCHEM_BUS_ROOT"] == "mine" and spec.environment["AUTOCHEM_LOG_LEVEL"] == "DEBUG"
        # the endpoint is the container network's, a plain value: it stands
        assert spec.environment["AUTOCHEM_ZENOH_ENDPOINT"] == "tls/router:7447"
    defaults = load_compose(COMPOSE, env={})
    assert defaults["sim"].environment["AUTOCHEM_BUS_ROOT"] == "lab"
    assert defaults["sim"].environment["AUTOCHEM_SIM_RTF"] == "1"


def test_the_launched_services_get_the_shells_value(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AUTOCHEM_BUS_ROOT", "shellroot")
    port = free_port()
    with Launcher(COMPOSE, port=port, only=["heartbeat"], echo=False, data_dir=tmp_path) as up:
        assert up.environment(up.specs["heartbeat"])["AUTOCHEM_BUS_ROOT"] == "shellroot"
        up.wait_all_healthy()
        with Bus.open(replace(up.bus_config("executive"), root="shellroot")) as bus:
            assert bus.call(ping_route("heartbeat"), Ping()).service == "heartbeat"
            assert bus.alive_services() == ["heartbeat"]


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
