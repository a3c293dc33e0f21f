"""The one error type the recorder's commands raise for bad input; ``__main__`` turns it into an exit code.

Exit codes: 1 a file problem (missing, not MCAP, truncated, refusing to overwrite), 2 bad usage
(a bad key expression, ``--remap`` or option), 3 the router did not answer.
"""

from __future__ import annotations

EXIT_FILE = 1
EXIT_USAGE = 2
EXIT_BUS = 3


class RecorderError(Exception):
    """A failure the user can fix; ``message`` says what and how. No traceback is shown for it."""

    def __init__(self, message: str, exit_code: int = EXIT_FILE) -> None:
        super().__init__(message)
        self.message = message
        self.exit_code = exit_code
