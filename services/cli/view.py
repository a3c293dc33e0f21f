"""``autochem view``: the live Foxglove WebSocket view (``python -m services.viewer``), with the rest
of the line handed to its parser. Without ``--endpoint`` or AUTOCHEM_ZENOH_ENDPOINT it joins the
system ``autochem up`` runs on this machine, as the read-only ``viewer`` identity."""

from __future__ import annotations

import argparse
import os

from services.launcher import ROUTER_PORT
from services.runtime.config import local_system_env

DESCRIPTION = "The live view: python -m services.viewer, options and all (a Foxglove WebSocket server)."
EXIT_CODES = ((0, "stopped (SIGINT or SIGTERM)"), (2, "bad usage or configuration, or the port is taken"),
              (3, "no router answered"))
FORWARD = True
"""``autochem`` leaves the rest of the line (``args.rest``) to the viewer's parser."""


def add_arguments(ap: argparse.ArgumentParser) -> None:
    # --port is autochem's (the local router's), so the WebSocket port has a name of its own here;
    # the viewer's parser reads every other option
    ap.add_argument("--ws-port", type=int, default=None, help="the WebSocket port to serve on (default 8765)")


def run(args: argparse.Namespace) -> int:
    from services.viewer.bridge import main

    rest = list(args.rest)
    if args.ws_port is not None:
        rest += ["--port", str(args.ws_port)]
    if "--endpoint" not in rest and (args.port is not None or "AUTOCHEM_ZENOH_ENDPOINT" not in os.environ):
        env = dict(os.environ)
        env.pop("AUTOCHEM_ZENOH_ENDPOINT", None)
        os.environ.update(local_system_env(env, args.port or ROUTER_PORT))
        os.environ.setdefault("AUTOCHEM_IDENTITY", "viewer")
    return main(rest)
