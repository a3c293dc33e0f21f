"""A service started by the launcher inherits only an allow-list of the launcher's environment."""

from __future__ import annotations

import json
import os
import pathlib
import sys

import pytest

from services.launcher import COMPOSE, Launcher
from services.launcher_env import inherited
from tests.waits import wait_until

HOST = {
    "PATH": "/usr/bin", "HOME": "/home/lab", "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8", "PYTHONPATH": "/x",
    "MUJOCO_GL": "egl", "AUTOCHEM_BUS_ROOT": "lab", "AUTOCHEM_SIM_SEED": "3",
    "AUTOCHEM_LLM_OPENAI_API_KEY": "sk-autochem", "OPENAI_API_KEY": "sk-host", "AWS_SECRET_ACCESS_KEY": "aws",
    "GITHUB_TOKEN": "gh", "SOME_TOOL_SETTING": "1",
}


def test_inherited_keeps_the_allow_list_and_what_is_listed() -> None:
    env = inherited(HOST)
    assert set(env) == {"PATH", "HOME", "LANG", "LC_ALL", "PYTHONPATH", "MUJOCO_GL", "AUTOCHEM_BUS_ROOT",
                        "AUTOCHEM_SIM_SEED"}
    assert inherited(HOST, ["OPENAI_API_KEY"])["OPENAI_API_KEY"] == "sk-host"


def test_each_compose_service_gets_only_its_variables(monkeypatch: pytest.MonkeyPatch) -> None:
    for k in list(os.environ):
        monkeypatch.delenv(k)
    for k, v in HOST.items():
        monkeypatch.setenv(k, v)
    launcher = Launcher(COMPOSE, echo=False)
    envs = {n: launcher.environment(s) for n, s in launcher.specs.items()}
    for name, env in envs.items():
        for secret in ("OPENAI_API_KEY", "AWS_SECRET_ACCESS_KEY", "GITHUB_TOKEN", "SOME_TOOL_SETTING"):
            assert secret not in env, f"{name} inherited {secret}"
        assert env["PATH"] == "/usr/bin" and env["AUTOCHEM_SIM_SEED"] == "3" and env["PYTHONUNBUFFERED"] == "1"
        assert ("AUTOCHEM_LLM_OPENAI_API_KEY" in env) == (name == "llm"), name
    assert envs["llm"]["AUTOCHEM_LLM_OPENAI_API_KEY"] == "sk-autochem"
    assert envs["llm"]["HF_HUB_OFFLINE"] == "1" and "HF_HUB_OFFLINE" not in envs["sim"]


def test_a_started_service_sees_the_filtered_environment(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    compose = tmp_path / "compose.yaml"
    compose.write_text(
        "services:\n"
        "  show:\n"
        f"    command: [\"{sys.executable}\", \"-c\", \"import os, json; print('ENV ' + json.dumps(sorted(os.environ)))\"]\n"
        "    environment:\n"
        "      GIVEN: here\n"
        "      PASSED:\n")
    monkeypatch.setenv("PASSED", "through")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-host")
    monkeypatch.setenv("NOT_LISTED", "x")
    with Launcher(compose, echo=False) as up:
        line = wait_until(lambda: next((x for x in up.procs["show"].lines if x.startswith("ENV")), None),
                          timeout_s=20, what="the service's environment line")
    names = json.loads(line[4:])
    assert "GIVEN" in names and "PASSED" in names and "PATH" in names
    assert "OPENAI_API_KEY" not in names and "NOT_LISTED" not in names
