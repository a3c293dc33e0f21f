"""``compose.yaml`` as data: its services (command, environment, healthcheck, dependencies, restart
policy, profiles), interpolated from an environment as Docker Compose does (``${VAR:-default}``
yields to a VAR set there), in start order, and the rewrites that turn its container network into
one machine (``LocalRewrite``). ``services.launcher`` runs what this module reads.
"""

from __future__ import annotations

import os
import pathlib
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

ROOT = pathlib.Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "compose.yaml"

class ComposeError(ValueError):
    """compose.yaml is malformed or names something that does not exist; the message says what."""


@dataclass(frozen=True)
class HealthCheck:
    test: tuple[str, ...]
    interval_s: float
    timeout_s: float
    retries: int
    start_period_s: float


@dataclass(frozen=True)
class ServiceSpec:
    """One compose service, as the launcher runs it."""

    name: str
    command: tuple[str, ...]
    environment: dict[str, str]
    depends_on: dict[str, str]  # name -> condition (service_started | service_healthy)
    volumes: tuple[tuple[str, str], ...]  # (host path, container path)
    healthcheck: HealthCheck | None
    restart: str = "no"
    passthrough: tuple[str, ...] = ()  # names listed without a value: the launcher's value passes through


def _duration(v: Any, what: str) -> float:
    if isinstance(v, int | float):
        return float(v)
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)(ms|s|m)?\s*", str(v))
    if not m:
        raise ComposeError(f"{what}: {v!r} is not a duration like 5s")
    n, unit = float(m.group(1)), m.group(2) or "s"
    return n / 1000 if unit == "ms" else n * 60 if unit == "m" else n


def _command(v: Any, what: str) -> tuple[str, ...]:
    if isinstance(v, str):
        return tuple(v.split())
    if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        return tuple(v)
    raise ComposeError(f"{what}: expected a command list of strings, got {v!r}")


def _environment(v: Any, what: str) -> dict[str, str]:
    """The variables compose sets with a value (names without one are ``_passthrough``)."""
    if v is None:
        return {}
    if isinstance(v, dict):
        return {str(k): str(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        out = {}
        for item in v:
            k, sep, x = str(item).partition("=")
            if sep:
                out[k] = x
        return out
    raise ComposeError(f"{what}: environment must be a mapping or a list")


def _passthrough(v: Any) -> tuple[str, ...]:
    """The names compose lists without a value: each takes the launcher's value, as in Docker Compose."""
    if isinstance(v, dict):
        return tuple(str(k) for k, x in v.items() if x is None)
    if isinstance(v, list):
        return tuple(str(item) for item in v if "=" not in str(item))
    return ()


def _healthcheck(v: Any, what: str) -> HealthCheck | None:
    if not v:
        return None
    test = v.get("test")
    if isinstance(test, list) and test and test[0] in ("CMD", "CMD-SHELL"):
        test = test[1:] if test[0] == "CMD" else ["sh", "-c", " ".join(test[1:])]
    return HealthCheck(
        test=_command(test, f"{what}.healthcheck.test"),
        interval_s=_duration(v.get("interval", "5s"), f"{what}.healthcheck.interval"),
        timeout_s=_duration(v.get("timeout", "5s"), f"{what}.healthcheck.timeout"),
        retries=int(v.get("retries", 3)),
        start_period_s=_duration(v.get("start_period", "0s"), f"{what}.healthcheck.start_period"),
    )


_VAR = re.compile(r"\$\$|\$\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?[-?])([^}]*))?\}|\$([A-Za-z_][A-Za-z0-9_]*)")


def interpolate(value: str, env: Mapping[str, str], what: str = "compose") -> str:
    """Compose's variable substitution: ``${VAR}``, ``$VAR``, ``${VAR:-default}`` (unset or empty),
    ``${VAR-default}`` (unset), ``${VAR:?message}``/``${VAR?message}`` (an error), ``$$`` (a ``$``).
    Raises ComposeError for a required variable that is not set."""

    def sub(m: re.Match[str]) -> str:
        if m.group(0) == "$$":
            return "$"
        name = m.group(1) or m.group(4)
        op, arg = m.group(2), m.group(3) or ""
        have = env.get(name)
        missing = have is None or (have == "" and op is not None and op.startswith(":"))
        if op is None or not missing:
            return have or ""
        if op.endswith("?"):
            raise ComposeError(f"{what}: {name} is required: {arg or 'it is not set'}")
        return arg

    return _VAR.sub(sub, value)


def _interpolated(v: Any, env: Mapping[str, str], what: str) -> Any:
    if isinstance(v, str):
        return interpolate(v, env, what)
    if isinstance(v, list):
        return [_interpolated(x, env, what) for x in v]
    if isinstance(v, dict):
        return {k: _interpolated(x, env, f"{what}.{k}") for k, x in v.items()}
    return v


def load_compose(path: pathlib.Path = COMPOSE, *, profiles: Sequence[str] = (),
                 env: Mapping[str, str] | None = None) -> dict[str, ServiceSpec]:
    """Parse the services of a compose file (YAML anchors and merge keys resolved). Raises ComposeError.

    As Docker Compose does: values are interpolated from ``env`` (default: this process's
    environment), so a ``${VAR:-default}`` in the file yields to a VAR set in the shell while a
    plain value does not; a service with ``profiles`` is left out unless one of them is in
    ``profiles``, and so is a dependency on it marked ``required: false``.
    """
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ComposeError(f"cannot read {path}: {exc}") from None
    services = (doc or {}).get("services")
    if not isinstance(services, dict) or not services:
        raise ComposeError(f"{path}: no services")
    services = _interpolated(services, os.environ if env is None else env, path.name)
    active = {n for n, s in services.items() if not s.get("profiles") or set(s["profiles"]) & set(profiles)}
    specs: dict[str, ServiceSpec] = {}
    for name, s in services.items():
        if name not in active:
            continue
        what = f"{path.name}: services.{name}"
        if "command" not in s:
            raise ComposeError(f"{what}: no command")
        deps = s.get("depends_on") or {}
        if isinstance(deps, list):
            deps = {d: {"condition": "service_started"} for d in deps}
        for d, c in list(deps.items()):
            if d in services and d not in active:
                if (c or {}).get("required", True):
                    raise ComposeError(f"{what} depends on {d}, which only runs with profile "
                                       f"{', '.join(services[d]['profiles'])}")
                del deps[d]
        vols = []
        for vol in s.get("volumes") or []:
            host, sep, cont = str(vol).partition(":")
            if not sep:
                raise ComposeError(f"{what}: volume {vol!r} is not HOST:CONTAINER")
            vols.append((host, cont.split(":")[0]))
        specs[name] = ServiceSpec(
            name=name,
            command=_command(s["command"], f"{what}.command"),
            environment=_environment(s.get("environment"), what),
            depends_on={d: (c or {}).get("condition", "service_started") for d, c in deps.items()},
            volumes=tuple(vols),
            healthcheck=_healthcheck(s.get("healthcheck"), what),
            restart=str(s.get("restart", "no")),
            passthrough=_passthrough(s.get("environment")),
        )
    for spec in specs.values():
        for d in spec.depends_on:
            if d not in specs:
                raise ComposeError(f"{path.name}: {spec.name} depends on unknown service {d!r}")
    return specs


def start_order(specs: Mapping[str, ServiceSpec]) -> list[str]:
    """Services ordered so that each comes after its dependencies. Raises ComposeError on a cycle."""
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(n: str, path: tuple[str, ...]) -> None:
        if state.get(n) == 2:
            return
        if state.get(n) == 1:
            raise ComposeError(f"dependency cycle: {' -> '.join(path + (n,))}")
        state[n] = 1
        for d in specs[n].depends_on:
            visit(d, path + (n,))
        state[n] = 2
        order.append(n)

    for n in specs:
        visit(n, ())
    return order


@dataclass(frozen=True)
class LocalRewrite:
    """How a container setting becomes a local one (see the module docstring)."""

    service_names: frozenset[str]
    port_map: Mapping[int, int]
    volume_map: tuple[tuple[str, str], ...]  # (container path, local absolute path)
    publish_host: str = "127.0.0.1"  # what a listen-on-every-interface address becomes

    def value(self, v: str) -> str:
        def endpoint(m: re.Match[str]) -> str:
            host, port = m.group(2), int(m.group(3))
            if host in ("0.0.0.0", "[::]"):
                host = self.publish_host
            elif host in self.service_names or host in ("localhost", "127.0.0.1"):
                host = "127.0.0.1"
            return f"{m.group(1)}/{host}:{self.port_map.get(port, port)}"

        v = re.sub(r"\b(tcp|udp|tls|quic)/([\w.\-\[\]:]+?):(\d+)\b", endpoint, v)
        for cont, local in self.volume_map:
            if v == cont or v.startswith(cont + "/"):
                v = local + v[len(cont):]
        return v

    def command(self, cmd: Sequence[str]) -> list[str]:
        out = [self.value(c) for c in cmd]
        if out and out[0] in ("python", "python3"):
            out[0] = sys.executable
        return out
