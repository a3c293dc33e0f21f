"""Every entry point's ``--help``: what it does, the environment it reads, its exit codes.

A service's ``main()`` hands its summary and its own variables to ``run_service``, which parses the
command line with ``service_parser`` before it reads any configuration or opens the bus: ``--help``
prints the usage and exits 0, an unknown argument exits 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from services.runtime.config import BUS_ENVIRONMENT

Variables = Sequence[tuple[str, str]]
"""(variable, what it means and its default), in the order ``--help`` lists them."""

SERVICE_EXIT_CODES: tuple[tuple[int, str], ...] = (
    (0, "clean stop (SIGINT or SIGTERM)"),
    (2, "bad usage or bad configuration: the message names the argument or the variable"),
    (3, "no router within AUTOCHEM_CONNECT_TIMEOUT_S"),
)


def epilog(variables: Variables = (), exit_codes: Sequence[tuple[int, str]] = SERVICE_EXIT_CODES, *,
           bus: bool = True) -> str:
    """The environment and exit-code sections of a usage text."""
    rows = [*variables, *(BUS_ENVIRONMENT if bus else ())]
    width = max((len(v) for v, _ in rows), default=0)
    lines = ["environment:"] + [f"  {v:<{width}}  {what}" for v, what in rows] if rows else []
    lines += ["", "exit codes:"] + [f"  {code}  {what}" for code, what in exit_codes]
    return "\n".join(lines)


def service_parser(prog: str, summary: str, variables: Variables = (), *,
                   exit_codes: Sequence[tuple[int, str]] = SERVICE_EXIT_CODES, bus: bool = True) -> argparse.ArgumentParser:
    """An argument parser whose ``--help`` names ``prog`` and lists ``variables`` (then the bus's own,
    when ``bus``) and ``exit_codes``. It takes no arguments of its own: add them to it."""
    return argparse.ArgumentParser(prog=prog, description=summary, epilog=epilog(variables, exit_codes, bus=bus),
                  formatter_class=argparse.RawDescriptionHelpFormatter)
