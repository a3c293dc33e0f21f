"""``autochem`` (``python -m services``): the command registry, ``run``'s exit codes against an
executive on the bus, and ``--help``, unknown arguments and a bad log level on every entry point."""

from __future__ import annotations

import importlib
import os
import pathlib
import re
import subprocess
import sys
import threading
import tomllib
from collections.abc import Iterator

import pytest

from schemas import executive as ex
from schemas.base import Error
from services.__main__ import COMMANDS
from services.certs import ensure_certs
from services.cli.progress import BarDisplay, LineDisplay
from services.runtime.bus import Bus, ServiceError
from tests.conftest import free_port
from tests.secure_bus import SecureRouter, identity_config, start_secure_router

Router = SecureRouter

ROOT = pathlib.Path(__file__).resolve().parent.parent
# a clean environment: no bus settings of the shell that runs the tests leak into the commands
ENV = {k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")}


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    folder = tmp_path_factory.mktemp("certs")
    ensure_certs(folder)
    return folder


@pytest.fixture
def router(certs: pathlib.Path) -> Iterator[SecureRouter]:
    """A router on this machine as ``autochem up`` starts it: mutual TLS, the access control on."""
    r = start_secure_router(certs)
    yield r
    r.stop()


CERTS: list[pathlib.Path] = []  # the certificates the commands present (the module's folder, once made)


def autochem(*args: str, timeout_s: float = 60, **env: str) -> subprocess.CompletedProcess[str]:
    extra = {"AUTOCHEM_CERTS_DIR": str(CERTS[0])} if CERTS else {}
    return subprocess.run([sys.executable, "-m", "services", *args], capture_output=True, text=True,
                          timeout=timeout_s, env={**ENV, **extra, **env}, cwd=ROOT)


@pytest.fixture(autouse=True)
def _present(certs: pathlib.Path) -> Iterator[None]:
    CERTS[:] = [certs]
    yield


# -- the registry ---------------------------------------------------------------------------------

def test_the_console_script_is_this_command_line() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"autochem": "services.__main__:main"}


def test_every_registered_command_has_a_module_that_runs_it() -> None:
    assert {"up", "ps", "run", "record", "play"} <= set(COMMANDS)
    for name, cmd in COMMANDS.items():
        mod = importlib.import_module(cmd.module)
        for attr in ("add_arguments", "run", "DESCRIPTION", "EXIT_CODES"):
            assert hasattr(mod, attr), f"{name}: {cmd.module} has no {attr}"
        assert {code for code, _ in mod.EXIT_CODES} <= {0, 1, 2, 3}, name


def test_unknown_commands_and_arguments_are_usage_errors() -> None:
    r = autochem("bogus")
    assert r.returncode == 2 and "invalid choice: 'bogus'" in r.stderr and "'run'" in r.stderr
    assert autochem().returncode == 2
    r = autochem("run", "x", "--bogus")
    assert r.returncode == 2 and "--bogus" in r.stderr
    r = autochem("run")
    assert r.returncode == 2 and "sentence" in r.stderr


def test_options_go_before_or_after_the_command() -> None:
    port = str(free_port())  # nothing listens there: each form reaches the bus and finds no router
    for argv in (["--port", port, "run", "x"], ["run", "x", "--port", port], ["run", "--port", port, "x"]):
        r = autochem(*argv, AUTOCHEM_CONNECT_TIMEOUT_S="0.5")
        assert r.returncode == 3, (argv, r.stderr)
        assert f"tls/127.0.0.1:{port}" in r.stderr


# -- --help on every entry point ------------------------------------------------------------------

SERVICES = ("sim", "planner", "perception", "skills", "executive", "llm", "router", "heartbeat", "viz")
# a router that is not there, and a long connect time-out: an entry point that opened the bus
# would still be retrying it when the time-out of the call below ends
NO_ROUTER = {"AUTOCHEM_ZENOH_ENDPOINT": f"tcp/127.0.0.1:{free_port()}", "AUTOCHEM_CONNECT_TIMEOUT_S": "300"}


def _run(module: str, *args: str, timeout_s: float = 60, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout_s,
                          env={**ENV, **NO_ROUTER, **env}, cwd=ROOT)


def _variables_read(package: pathlib.Path) -> set[str]:
    """The AUTOCHEM_ variables a package's source passes to a call or an index (``env.get("...")``)."""
    names: set[str] = set()
    for f in package.rglob("*.py"):
        names |= set(re.findall(r"""[(\[]\s*["'](AUTOCHEM_[A-Z0-9_]*[A-Z0-9])["']""", f.read_text()))
    return names


@pytest.mark.parametrize("service", SERVICES)
def test_every_service_answers_help_without_starting(service: str) -> None:
    r = _run(f"services.{service}", "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: python -m services.{service}")
    assert "exit codes:" in r.stdout and "  2  bad usage or bad configuration" in r.stdout
    missing = _variables_read(ROOT / "services" / service) - set(re.findall(r"AUTOCHEM_[A-Z0-9_]+", r.stdout))
    assert not missing, f"--help does not name {sorted(missing)}"
    if service != "router":
        assert "AUTOCHEM_ZENOH_ENDPOINT" in r.stdout and "AUTOCHEM_LOG_LEVEL" in r.stdout


@pytest.mark.parametrize(("argv", "prog", "bus"), [
    (["services.viewer"], "python -m services.viewer", True), (["services", "view"], "python -m services.viewer", True),
    (["services.certs"], "python -m services.certs", False), (["services", "certs"], "python -m services.certs", False)])
def test_the_viewer_and_the_certificate_tool_answer_help(argv: list[str], prog: str, bus: bool) -> None:
    # autochem view and certs hand the rest of the line to these tools' own parsers
    r = _run(*argv, "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: {prog}"), r.stdout[:200]
    assert "exit codes:" in r.stdout and ("AUTOCHEM_ZENOH_ENDPOINT" in r.stdout) == bus


@pytest.mark.parametrize("argv", [["services"], ["services", "run"], ["services", "up"], ["services", "record"],
                                  ["services", "play"], ["recorder"], ["recorder", "record"], ["services.probe"]])
def test_the_command_lines_answer_help(argv: list[str]) -> None:
    r = _run(*argv, "--help")
    assert r.returncode == 0, r.stderr
    prog = {"services": "autochem", "recorder": "python -m recorder", "services.probe": "python -m services.probe"}
    assert r.stdout.startswith(f"usage: {prog[argv[0]]}{' ' + argv[1] if len(argv) > 1 else ''}"), r.stdout[:200]
    assert "exit codes:" in r.stdout and "AUTOCHEM_ZENOH_ENDPOINT" in r.stdout


@pytest.mark.parametrize("service", ["heartbeat", "router", "executive", "skills"])
def test_an_unknown_argument_is_exit_2(service: str) -> None:
    r = _run(f"services.{service}", "--bogus")
    assert r.returncode == 2 and "unrecognized arguments: --bogus" in r.stderr


@pytest.mark.parametrize("argv", [["services.heartbeat"], ["services.router"], ["services.executive"],
                                  ["services.sim"], ["recorder", "record", "--out", "x.mcap"],
                                  ["services", "ps"], ["services", "run", "x"], ["services.probe", "heartbeat"]])
def test_a_bad_log_level_is_one_line_and_exit_2(argv: list[str], tmp_path: pathlib.Path) -> None:
    r = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=60, cwd=tmp_path,
                       # the router checks for its certificates first
                       env={**ENV, **NO_ROUTER, "AUTOCHEM_LOG_LEVEL": "LOUD", "PYTHONPATH": str(ROOT),
                            "AUTOCHEM_BUS_INSECURE": "1"})
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "AUTOCHEM_LOG_LEVEL" in lines[0] and "'LOUD'" in lines[0], r.stderr


# -- autochem run against an executive on the bus ---------------------------------------------------

REFUSAL = "run 0123456789 is still running; cancel it or wait"


class FakeExecutive:
    """The executive's routes, scripted by the sentence: ``succeed``, ``refuse`` (the rpc refuses),
    ``fail`` (refused before anything moved), ``fail-moved`` (failed mid-run), ``quiet`` (no events:
    only the report rpc says the run ended), ``hang`` (runs until cancelled)."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.progress, self.final = bus.publisher(ex.PROGRESS), bus.publisher(ex.FINAL)
        self.reports: dict[str, ex.RunReport] = {}
        self.texts: dict[str, str] = {}
        self.cancelled: list[str] = []
        self._n = 0
        bus.serve(ex.RUN, self.run)
        bus.serve(ex.REPORT, self.report)
        bus.serve(ex.CANCEL, self.cancel)

    def run(self, req: ex.RunRequest) -> ex.RunAccepted:
        if req.text == "refuse":
            raise ServiceError(Error(code="invalid_request", message=REFUSAL))
        self._n += 1
        run_id = f"run{self._n}"
        self.texts[run_id] = req.text
        threading.Thread(target=self._play, args=(run_id, req.text), daemon=True).start()
        return ex.RunAccepted(run_id=run_id)

    def _play(self, run_id: str, text: str) -> None:
        def phase(step: int, op: str, phase: str, detail: str = "") -> None:
            self.progress.put(ex.RunProgress(run_id=run_id, step=step, operator=op, phase=phase,  # type: ignore[arg-type]
                                             elapsed_s=0.1, detail=detail))

        if text == "hang":
            return
        if text != "quiet":
            phase(0, "", "generate", text)
            phase(0, "", "validate", "1 steps")
            phase(1, "Stir", "reason")
            phase(1, "Stir", "plan", "Stir with gripper2, attempt 1")
        if text == "fail":
            err = Error(code="infeasible", message="flask_B is empty: nothing to stir", step=1)
            rep = ex.RunReport(run_id=run_id, text=text, status="failed", failed_step=1, error=err, moved=False,
                               steps=(ex.StepReport(index=1, operator="Stir", status="failed", error=err),))
        elif text == "fail-moved":
            err = Error(code="planning_failed", message="the grip reaches 12 mm into beaker_B", step=1)
            rep = ex.RunReport(run_id=run_id, text=text, status="failed", failed_step=1, error=err, moved=True,
                               steps=(ex.StepReport(index=1, operator="Stir", status="failed", error=err),))
        else:
            rep = ex.RunReport(run_id=run_id, text=text, status="succeeded", elapsed_s=12.5, moved=True,
                               steps=(ex.StepReport(index=1, operator="Stir", status="succeeded",
                                                    planning_time_s=1.5, plan_attempts=1),))
        self.reports[run_id] = rep
        if text != "quiet":
            phase(1, "Stir", "execute", "stir flask_B at 300 rpm for 10 s")
            phase(0, "", "finish", rep.status)
            self.final.put(rep)

    def report(self, ref: ex.RunRef) -> ex.RunReport:
        if ref.run_id in self.reports:
            return self.reports[ref.run_id]
        return ex.RunReport(run_id=ref.run_id, text=self.texts.get(ref.run_id, ""), status="running")

    def cancel(self, ref: ex.RunRef) -> ex.CancelReply:
        self.cancelled.append(ref.run_id)
        rep = ex.RunReport(run_id=ref.run_id, text=self.texts[ref.run_id], status="cancelled", moved=True)
        self.reports[ref.run_id] = rep
        self.final.put(rep)
        return ex.CancelReply(run_id=ref.run_id, cancelled=True, detail="the arm is stopped; the report follows")


@pytest.fixture
def executive(router: Router) -> Iterator[tuple[Router, FakeExecutive]]:
    with Bus.open(identity_config(router.certs, "executive", router.endpoint)) as bus:
        yield router, FakeExecutive(bus)


def test_run_succeeds_with_progress_and_the_report(executive: tuple[Router, FakeExecutive]) -> None:
    router, _ = executive
    r = autochem("run", "succeed", "--port", str(router.port))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == "succeeded in 12.5 s: succeed"
    assert "1. Stir: succeeded; planning 1.5 s (1 plan(s))" in r.stdout
    # not a terminal: one plain line per phase, all of them, no carriage returns
    assert r.stderr.splitlines() == ["run run1: succeed", "protocol: generate (succeed) [0.1 s]",
                                     "protocol: validate (1 steps) [0.1 s]", "step 1 Stir: reason [0.1 s]",
                                     "step 1 Stir: plan (Stir with gripper2, attempt 1) [0.1 s]",
                                     "step 1 Stir: execute (stir flask_B at 300 rpm for 10 s) [0.1 s]",
                                     "run ended: succeeded [0.1 s]"]
    assert "\r" not in r.stderr


def test_run_json_prints_the_run_report(executive: tuple[Router, FakeExecutive]) -> None:
    router, _ = executive
    r = autochem("--port", str(router.port), "run", "--json", "--progress", "off", "succeed")
    assert r.returncode == 0 and r.stderr == ""
    import msgspec

    rep = msgspec.json.decode(r.stdout, type=ex.RunReport)
    assert rep.status == "succeeded" and rep.steps[0].plan_attempts == 1


def test_a_refused_run_exits_1_with_the_executives_error(executive: tuple[Router, FakeExecutive]) -> None:
    router, _ = executive
    r = autochem("run", "refuse", "--port", str(router.port))
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == f"autochem run: the executive refused the run: {REFUSAL}"


@pytest.mark.parametrize(("text", "why"), [
    ("fail", "refused before anything moved at step 1 (Stir): flask_B is empty: nothing to stir"),
    ("fail-moved", "failed at step 1 (Stir): the grip reaches 12 mm into beaker_B"),
])
def test_a_failed_run_exits_1_naming_the_step(executive: tuple[Router, FakeExecutive], text: str, why: str) -> None:
    router, _ = executive
    r = autochem("run", text, "--port", str(router.port))
    assert r.returncode == 1
    assert r.stdout.splitlines()[0].startswith("failed in")
    assert r.stderr.strip().splitlines()[-1] == f"autochem run: {why}"


def test_a_run_whose_events_never_come_ends_by_its_report(executive: tuple[Router, FakeExecutive]) -> None:
    router, _ = executive
    r = autochem("run", "quiet", "--port", str(router.port))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("succeeded")


def test_a_timeout_cancels_the_run(executive: tuple[Router, FakeExecutive]) -> None:
    router, fake = executive
    r = autochem("run", "hang", "--timeout", "1", "--port", str(router.port))
    assert r.returncode == 1
    assert fake.cancelled == ["run1"]
    assert "no report after 1 s: cancelling run run1" in r.stderr
    assert r.stderr.strip().splitlines()[-1] == "autochem run: cancelled"


def test_no_executive_is_exit_1_and_no_router_exit_3(router: Router) -> None:
    r = autochem("run", "x", "--port", str(router.port))
    assert r.returncode == 1 and "no executive answered (is it running?)" in r.stderr
    r = autochem("run", "x", "--port", str(free_port()), AUTOCHEM_CONNECT_TIMEOUT_S="0.5")
    assert r.returncode == 3 and "no Zenoh router answered" in r.stderr
    r = autochem("ps", "--port", str(free_port()), AUTOCHEM_CONNECT_TIMEOUT_S="0.5")
    assert r.returncode == 3


def test_the_port_option_wins_over_the_environment(router: Router) -> None:
    r = autochem("ps", "--port", str(router.port), AUTOCHEM_ZENOH_ENDPOINT=f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode == 0 and r.stdout.strip() == "no service is alive"


# -- the progress display ---------------------------------------------------------------------------

class _Tty(list[str]):
    def write(self, s: str) -> int:
        self.append(s)
        return len(s)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return True


def _events(*phases: tuple[int, str]) -> list[ex.RunProgress]:
    return [ex.RunProgress(run_id="r", step=s, operator="Stir" if s else "", phase=p, elapsed_s=1.0)  # type: ignore[arg-type]
            for s, p in phases]


def test_bars_advance_through_a_steps_phases_and_never_back() -> None:
    out = _Tty()
    d = BarDisplay(out)  # type: ignore[arg-type]
    ev = _events((0, "generate"), (0, "validate"), (1, "ground"), (1, "reason"), (1, "plan"), (1, "ground"))
    for e in ev[:3]:
        d.phase(e)
    assert d._bar is not None and d._bar.desc.startswith("step 1 Stir") and d._bar.n == 4  # ground is 4th of 8
    for e in ev[3:]:
        d.phase(e)
    assert d._bar.n == 6  # plan (after feasibility); the second ground keeps it there
    d.close()
    text = "".join(out)
    assert "protocol" in text and "step 1 Stir" in text and "\r" in text  # a terminal gets redrawn bars


def test_lines_are_one_per_phase() -> None:
    out = _Tty()
    d = LineDisplay(out)  # type: ignore[arg-type]
    for e in _events((0, "generate"), (1, "plan")):
        d.phase(e)
    assert "".join(out).splitlines() == ["protocol: generate [1.0 s]", "step 1 Stir: plan [1.0 s]"]


# -- record and play are the recorder's -------------------------------------------------------------

def test_record_and_play_hand_their_options_to_the_recorder(router: Router, tmp_path: pathlib.Path) -> None:
    out = tmp_path / "run.mcap"
    r = autochem("record", "--out", str(out), "--duration", "1", "--progress-s", "0", "--port", str(router.port))
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 0
    r = autochem("--port", str(router.port), "play", str(out), "--prefix", "replay", "--progress-s", "0")
    assert r.returncode == 0, r.stderr
    r = autochem("play", str(tmp_path / "missing.mcap"), "--prefix", "replay", "--port", str(router.port))
    assert r.returncode == 1 and "missing.mcap" in r.stderr
    r = autochem("record", "--port", str(router.port))  # no --out: the recorder's own usage error
    assert r.returncode == 2 and "usage: autochem record" in r.stderr and "--out" in r.stderr
