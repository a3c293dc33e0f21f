"""The launcher's health watch: a hung service is restarted, a crashing one is given up loudly, the
restart budget comes back after a stable period, and ``python -m services ps`` shows what was given up."""

from __future__ import annotations

import io
import os
import pathlib
import signal
import subprocess
import sys
import threading

import pytest

from services.health_watch import HealthWatch, Policy, WatchConfig, WatchConfigError, ps_lines
from services.launcher import Launcher
from services.runtime.local import free_port
from tests.waits import wait_until


def _watch(cfg: WatchConfig, **policies: Policy) -> tuple[HealthWatch, list[str]]:
    said: list[str] = []
    return HealthWatch(cfg, policies, 0.0, said.append), said


def test_failed_checks_in_a_row_restart_and_a_pass_resets_the_count() -> None:
    hw, said = _watch(WatchConfig(interval_s=5, failures=3), svc=Policy("unless-stopped", True, 0.0))
    assert hw.check_due("svc", 0.0)
    hw.on_check_started("svc", 0.0)
    assert not hw.check_due("svc", 4.9) and hw.check_due("svc", 5.0)
    assert [hw.on_check("svc", False, t, "no answer") for t in (5, 10)] == ["none", "none"]
    assert hw.on_check("svc", True, 15) == "none" and hw.snapshot()[0].failures == 0
    assert [hw.on_check("svc", False, t, "timeout") for t in (20, 25, 30)] == ["none", "none", "restart"]
    assert said == ["restarting svc (3 healthchecks failed in a row (timeout); restart 1 of 5)"]
    hw.restarted("svc", 31, pid=42)
    s = hw.snapshot()[0]
    assert (s.state, s.restarts, s.pid, s.failures) == ("starting", 1, 42, 0)


def test_failures_in_the_start_period_do_not_count() -> None:
    hw, _ = _watch(WatchConfig(failures=1), svc=Policy("always", True, 10.0))
    assert hw.on_check("svc", False, 9.9) == "none" and hw.snapshot()[0].failures == 0
    assert hw.on_check("svc", False, 10.0) == "restart"


def test_the_budget_comes_back_after_a_stable_period() -> None:
    hw, said = _watch(WatchConfig(failures=1, stable_s=60, budget=2), svc=Policy("always", True, 0.0))
    assert hw.on_check("svc", False, 1) == "restart"
    hw.restarted("svc", 1, pid=2)
    assert hw.on_check("svc", True, 10) == "none" and hw.snapshot()[0].restarts == 1
    assert hw.on_check("svc", True, 69) == "none" and hw.snapshot()[0].restarts == 1
    assert hw.on_check("svc", True, 70) == "none" and hw.snapshot()[0].restarts == 0
    assert said[-1] == "svc has been healthy for 60 s: its restart budget of 2 is whole again (1 used)"


def test_a_crashing_service_backs_off_then_is_given_up_loudly() -> None:
    hw, said = _watch(WatchConfig(budget=2), svc=Policy("unless-stopped"))
    assert hw.on_exit("svc", 3, 0.0) == "none" and hw.state_of("svc") == "restarting"  # back-off 1 s
    assert hw.on_exit("svc", 3, 1.0) == "restart"
    hw.restarted("svc", 1.0, pid=10)
    assert hw.on_exit("svc", 3, 2.0) == "none" and hw.on_exit("svc", 3, 3.9) == "none"  # back-off 2 s
    assert hw.on_exit("svc", 3, 4.0) == "restart"
    hw.restarted("svc", 4.0, pid=11)
    assert hw.on_exit("svc", 3, 100.0) == "none" and hw.state_of("svc") == "exhausted"
    assert said[-1] == ("GAVE UP on svc: exited with code 3, and its 2 restarts are spent; it stays down until "
                        "the launcher is restarted")
    assert hw.on_exit("svc", 3, 200.0) == "none" and len(said) == 3, "given up once, said once"
    s = hw.snapshot()[0]
    assert (s.state, s.restarts, s.budget, s.pid) == ("exhausted", 2, 2, 0)
    line = ps_lines(["heartbeat"], hw.snapshot())[1]
    assert line.startswith("svc  exhausted") and "2/2" in line and line.endswith("<-- GIVEN UP")


def test_restart_policies_no_and_on_failure_are_kept() -> None:
    hw, _ = _watch(WatchConfig(), a=Policy("no"), b=Policy("on-failure"))
    assert hw.on_exit("a", 1, 5.0) == "none" and hw.state_of("a") == "stopped"
    assert hw.on_exit("b", 0, 5.0) == "none" and hw.state_of("b") == "stopped"


def test_watch_config_from_env_names_the_bad_variable() -> None:
    cfg = WatchConfig.from_env({"AUTOCHEM_HEALTH_INTERVAL_S": "2.5", "AUTOCHEM_RESTART_BUDGET": "1"})
    assert (cfg.interval_s, cfg.failures, cfg.budget) == (2.5, 3, 1)
    with pytest.raises(WatchConfigError, match="AUTOCHEM_HEALTH_FAILURES='x' is not a whole number"):
        WatchConfig.from_env({"AUTOCHEM_HEALTH_FAILURES": "x"})
    with pytest.raises(WatchConfigError, match="AUTOCHEM_HEALTH_INTERVAL_S must be > 0"):
        WatchConfig.from_env({"AUTOCHEM_HEALTH_INTERVAL_S": "0"})


# A service that answers "ok" on a TCP port, and a healthcheck that asks it: a stopped (SIGSTOP)
# process still has its socket accept connections, but never answers.
SERVER = ("import socket\n"
          "srv = socket.create_server(('127.0.0.1', {port}))\n"
          "while True:\n"
          "    c, _ = srv.accept(); c.sendall(b'ok'); c.close()\n")
CHECK = ("import socket, sys\n"
         "s = socket.create_connection(('127.0.0.1', {port}), 1); s.settimeout(1)\n"
         "sys.exit(0 if s.recv(2) == b'ok' else 1)\n")


def _compose(tmp: pathlib.Path, body: str) -> pathlib.Path:
    path = tmp / "compose.yaml"
    path.write_text("services:\n" + body)
    return path


def _py(code: str) -> str:
    return "[" + ", ".join(f'"{x}"' for x in (sys.executable, "-c", code.replace("\n", "\\n"))) + "]"


def test_a_hung_service_is_killed_and_restarted(tmp_path: pathlib.Path) -> None:
    port = free_port()
    compose = _compose(tmp_path, (
        "  hang:\n"
        f"    command: {_py(SERVER.format(port=port))}\n"
        "    restart: unless-stopped\n"
        "    healthcheck:\n"
        f"      test: {_py(CHECK.format(port=port))}\n"
        "      timeout: 1s\n"
        "      start_period: 0s\n"))
    out = io.StringIO()
    cfg = WatchConfig(interval_s=10, failures=2, stable_s=100)
    with Launcher(compose, echo=True, out=out, watch=cfg) as up:
        up.wait_healthy("hang", 30)
        first = up.procs["hang"].popen.pid
        up.watch_once(0.0, block=True)
        up.watch_once(0.0)  # takes the result
        assert up.watch_state()[0].state == "running"
        os.kill(first, signal.SIGSTOP)
        for t in (10.0, 20.0):
            up.watch_once(t, block=True)
            up.watch_once(t)
        state = up.watch_state()[0]
        second = up.procs["hang"].popen.pid
        assert second != first and state.restarts == 1 and state.state == "starting"
        assert "restarting hang (2 healthchecks failed in a row" in out.getvalue()
        assert _zombie_or_gone(first), "the hung process was left running"
        up.wait_healthy("hang", 30)
        for t in (30.0, 130.0):
            up.watch_once(t, block=True)
            up.watch_once(t)
        assert up.watch_state()[0].restarts == 0 and "its restart budget of 5 is whole again" in out.getvalue()


def _zombie_or_gone(pid: int) -> bool:
    try:
        return pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def test_a_crashing_service_is_given_up_and_ps_shows_it(tmp_path: pathlib.Path) -> None:
    port = free_port()
    compose = _compose(tmp_path, (
        "  router:\n"
        f"    command: [\"{sys.executable}\", \"-m\", \"services.router\"]\n"
        "    environment:\n"
        "      AUTOCHEM_ROUTER_LISTEN: tcp/0.0.0.0:7447\n"
        "      AUTOCHEM_BUS_INSECURE: \"1\"\n"  # an open router on loopback, as in the other launcher tests
        "  crash:\n"
        f"    command: {_py('import sys; sys.exit(3)')}\n"
        "    restart: unless-stopped\n"
        "    depends_on: [router]\n"))
    out = io.StringIO()
    stop = threading.Event()
    with Launcher(compose, port=port, echo=True, out=out, watch=WatchConfig(budget=1)) as up:
        watcher = threading.Thread(target=up.watch, args=(stop,), daemon=True)
        watcher.start()
        try:
            wait_until(lambda: up.health is not None and up.health.state_of("crash") == "exhausted", timeout_s=30,
                       what="the crashing service to be given up")
            ps = subprocess.run([sys.executable, "-m", "services", "ps"], capture_output=True, text=True, timeout=60,
                                env=dict(os.environ, AUTOCHEM_ZENOH_ENDPOINT=f"tcp/127.0.0.1:{port}"))
            probe = subprocess.run([sys.executable, "-m", "services.probe", "launcher"], capture_output=True, text=True,
                                   timeout=60, env=dict(os.environ, AUTOCHEM_ZENOH_ENDPOINT=f"tcp/127.0.0.1:{port}"))
        finally:
            stop.set()
            watcher.join(10)
    assert ps.returncode == 0, ps.stderr
    assert probe.returncode == 0 and "launcher answers" in probe.stdout, probe.stderr
    rows = {line.split()[0]: line for line in ps.stdout.splitlines()}
    assert rows["crash"].split()[1] == "exhausted" and rows["crash"].endswith("<-- GIVEN UP"), ps.stdout
    assert "exited with code 3" in rows["crash"] and rows["router"].split()[1] == "running"
    log = out.getvalue()
    assert "restarting crash (exited with code 3; restart 1 of 1)" in log
    assert "GAVE UP on crash: exited with code 3, and its 1 restarts are spent" in log
