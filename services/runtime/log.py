"""Structured logging: one line per record, ``key=value`` fields, with the service and request id.

Every record is one line: control characters (newline, CR, ESC and the rest of C0/C1, DEL, the
Unicode line separators) in the message, its arguments and the request id are written as escapes
(``\\n``, ``\\x1b``), so text that came from a message cannot forge a log line or a terminal
sequence. A traceback's lines are indented under the record.

The request id comes from a context variable that the bus sets while it runs a handler, so any
log call made while serving a request carries that request's id without passing it around.
"""

from __future__ import annotations

import contextvars
import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager


def _escape_table() -> dict[int, str]:
    table = {c: f"\\x{c:02x}" for c in [*range(0x20), 0x7F, *range(0x80, 0xA0)] if c != 0x09}
    table.update({0x0A: "\\n", 0x0D: "\\r", 0x2028: "\\u2028", 0x2029: "\\u2029"})
    return table


_ESCAPES = _escape_table()


def escape(text: str) -> str:
    """``text`` with every control character written as an escape (module docstring); tab is kept."""
    return text.translate(_ESCAPES)


_request_id: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")


def current_request_id() -> str:
    return _request_id.get()


@contextmanager
def request_context(request_id: str) -> Iterator[None]:
    """Log records emitted inside this block carry ``request_id``."""
    token = _request_id.set(request_id or "-")
    try:
        yield
    finally:
        _request_id.reset(token)


class _Formatter(logging.Formatter):
    def __init__(self, service: str) -> None:
        super().__init__()
        self.service = service

    def format(self, record: logging.LogRecord) -> str:
        t = time.strftime("%H:%M:%S", time.localtime(record.created)) + f".{int(record.msecs):03d}"
        msg = escape(record.getMessage())
        line = f"{t} {record.levelname:<7} svc={self.service} req={escape(_request_id.get())} {msg}"
        if record.exc_info:
            line += "".join("\n    " + escape(x) for x in self.formatException(record.exc_info).split("\n"))
        return line


def setup_logging(service: str, level: str = "INFO") -> logging.Logger:
    """Route the root logger to stderr with the structured format. Returns the service's logger."""
    if level not in ("DEBUG", "INFO", "WARNING", "ERROR"):
        raise ValueError(f"log level {level!r} is not DEBUG, INFO, WARNING or ERROR")
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(_Formatter(service))
    root.addHandler(h)
    root.setLevel(level)
    return logging.getLogger(f"autochem.{service}")
