"""``autochem`` (also ``python -m services``): the one command line of the system.

    autochem up                        # every service of compose.yaml as local processes; Ctrl-C stops them
    autochem up --only heartbeat       # one service and what it depends on
    autochem ps                        # which services are alive on the bus
    autochem run "stir flask_B for 10 s"   # one sentence through the executive: progress, then the report
    autochem record --out run.mcap     # the recorder's record and play, options and all
    autochem view                      # the live view for Foxglove or Lichtblick (ws://127.0.0.1:8765)
    autochem certs                     # the bus's local CA and certificates (autochem up makes them too)
    autochem demo                      # start, run the demo's sentences, stop, show the recording

``COMMANDS`` is the one registry of sub-commands: a name, the module that implements it and one
line of help. A module defines ``add_arguments(parser)``, ``run(args) -> int``, ``DESCRIPTION`` and
``EXIT_CODES`` (and ``FORWARD = True`` when its own parser reads the rest of the line); it is
imported only when its command runs. The common options (``--file``, ``--port``) are taken before
or after the sub-command.
"""

from __future__ import annotations

import argparse
import importlib
import pathlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType

from services.cli import EXIT_FAILED, EXIT_NO_ROUTER, EXIT_OK, EXIT_USAGE
from services.compose import COMPOSE
from services.launcher import ROUTER_PORT
from services.runtime.usage import epilog

PROG = "autochem"


@dataclass(frozen=True)
class Command:
    module: str
    help: str


COMMANDS: dict[str, Command] = {
    "up": Command("services.cli.up", "start the services of compose.yaml as local processes; Ctrl-C stops them"),
    "ps": Command("services.cli.ps", "list the services alive on the bus"),
    "run": Command("services.cli.run", "send one sentence to the executive; show its progress and its report"),
    "record": Command("services.cli.recording", "record the bus to an MCAP file (the recorder's record)"),
    "play": Command("services.cli.recording", "republish a recording with its timing (the recorder's play)"),
    "view": Command("services.cli.view", "serve the live view to Foxglove or Lichtblick (a Foxglove WebSocket server)"),
    "certs": Command("services.cli.certs", "create the bus's local CA and a certificate per identity (./certs)"),
    "demo": Command("services.cli.demo", "start the system, run the demo's sentences, stop, show the recording"),
}

EXIT_CODES = ((EXIT_OK, "done: the services stopped cleanly, the run succeeded"),
              (EXIT_FAILED, "a run failed or was refused, a service did not become healthy, a file problem"),
              (EXIT_USAGE, "bad usage or bad configuration: the message names the option or the variable"),
              (EXIT_NO_ROUTER, "no router answered"))


def _common_options(ap: argparse.ArgumentParser, top: bool) -> None:
    # after the sub-command they default to "not given", so that one given before it stands
    ap.add_argument("--file", type=pathlib.Path, default=COMPOSE if top else argparse.SUPPRESS,
                    help="the compose file (default: the project's compose.yaml)")
    ap.add_argument("--port", type=int, default=None if top else argparse.SUPPRESS,
                    help=f"the local router's port: the one up starts, the one the other commands join (default "
                    f"{ROUTER_PORT}; without --port they join AUTOCHEM_ZENOH_ENDPOINT when it is set)")


def _parser(chosen: tuple[str, ModuleType] | None) -> argparse.ArgumentParser:
    """The command line; only the ``chosen`` command's own arguments are declared (the others are
    not imported): without one, it only finds which command was asked for."""
    ap = argparse.ArgumentParser(prog=PROG, description="autochem: one sentence in, a finished experiment out.",
                                 epilog=epilog(exit_codes=EXIT_CODES) + f"\n\n'{PROG} COMMAND --help' for each command.",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    _common_options(ap, top=True)
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for name, cmd in COMMANDS.items():
        if chosen is None or chosen[0] != name:
            _common_options(sub.add_parser(name, help=cmd.help, add_help=False), top=False)
            continue
        mod = chosen[1]
        forward = getattr(mod, "FORWARD", False)
        p = sub.add_parser(name, help=cmd.help, description=mod.DESCRIPTION, add_help=not forward,
                           allow_abbrev=not forward, epilog=epilog(exit_codes=mod.EXIT_CODES),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        _common_options(p, top=False)
        mod.add_arguments(p)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = _parser(None).parse_known_args(argv)[0].cmd
    mod = importlib.import_module(COMMANDS[name].module)
    ap = _parser((name, mod))
    if getattr(mod, "FORWARD", False):
        args, rest = ap.parse_known_args(argv)
        args.rest = rest
    else:
        args = ap.parse_args(argv)
    try:
        rc: int = mod.run(args)
    except KeyboardInterrupt:
        return 130
    return rc


if __name__ == "__main__":
    sys.exit(main())
