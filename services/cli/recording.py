"""``autochem record`` and ``autochem play``: the recorder's own commands (``python -m recorder``),
with the rest of the line handed to its parser, so that its options and ``--help`` are the same."""

from __future__ import annotations

import argparse
import os

from recorder.__main__ import EXIT_CODES, main
from services.runtime.config import LOCAL_CERTS_DIR

DESCRIPTION = "The recorder's command of that name: python -m recorder record|play, options and all."
FORWARD = True
"""``autochem`` leaves the rest of the line (``args.rest``) to the recorder's parser."""

__all__ = ["DESCRIPTION", "EXIT_CODES", "FORWARD", "add_arguments", "run"]


def add_arguments(ap: argparse.ArgumentParser) -> None:
    del ap  # the recorder's parser reads the options


def run(args: argparse.Namespace) -> int:
    rest = list(args.rest)
    if args.port is not None and "--endpoint" not in rest:
        # the system autochem up runs on this machine, on that port: over TLS, as the recorder
        os.environ.setdefault("AUTOCHEM_CERTS_DIR", str(LOCAL_CERTS_DIR))
        rest += ["--endpoint", f"tls/127.0.0.1:{args.port}"]
    return main([args.cmd, *rest], prog="autochem")
