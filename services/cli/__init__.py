"""The sub-commands of ``autochem`` (``python -m services``), one module each; the registry of
names is ``services.__main__.COMMANDS``.

A command module defines ``add_arguments(parser)`` and ``run(args) -> int`` (the exit code). It is
imported only when its command runs, so ``autochem --help`` loads no torch and opens no bus.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping

from services.launcher import ROUTER_PORT
from services.runtime.config import BusConfig, local_system_env

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NO_ROUTER = 0, 1, 2, 3
"""The codes every ``autochem`` command keeps (docs/operations.md, Exit codes)."""

CONNECT_TIMEOUT_S = "3"
"""How long a command waits for the router by default: a person is waiting, a service is not."""


def bus_config(args: argparse.Namespace, service: str, env: Mapping[str, str] | None = None,
               identity: str = "operator") -> BusConfig:
    """The bus settings of a command that joins the bus, as ``identity`` (a person's commands are the
    ``operator``'s): ``--port`` (the system ``autochem up`` runs on this machine, over TLS with the
    certificates in ./certs) wins over ``AUTOCHEM_ZENOH_ENDPOINT``, which wins over that system on
    its default port. Raises ConfigError."""
    e = dict(os.environ if env is None else env)
    port = getattr(args, "port", None)
    if port is not None:
        e.pop("AUTOCHEM_ZENOH_ENDPOINT", None)
    e = local_system_env(e, port or ROUTER_PORT)
    e.setdefault("AUTOCHEM_CONNECT_TIMEOUT_S", CONNECT_TIMEOUT_S)
    return BusConfig.from_env(service, e, identity=identity)
