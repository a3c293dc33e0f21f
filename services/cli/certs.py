"""``autochem certs``: the bus's local CA and one certificate per identity (``python -m services.certs``),
with the rest of the line handed to its parser."""

from __future__ import annotations

import argparse

DESCRIPTION = "Create what is missing in the certificates folder: a local CA and a certificate per bus identity."
EXIT_CODES = ((0, "done (or nothing was missing)"), (1, "a file cannot be written or read"), (2, "bad usage"))
FORWARD = True
"""``autochem`` leaves the rest of the line (``args.rest``) to the certificate tool's parser."""


def add_arguments(ap: argparse.ArgumentParser) -> None:
    del ap  # the certificate tool's parser reads the options


def run(args: argparse.Namespace) -> int:
    from services.certs import main

    return main(list(args.rest))
