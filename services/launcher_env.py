"""What a service started by the launcher inherits from the launcher's environment: an allow-list.

A service gets only what it needs to run: the process basics below, the project's own
``AUTOCHEM_*`` variables except secrets, and the variables its compose service lists (``environment:`` with a
value sets it; a name without a value, ``OPENAI_API_KEY:`` or ``- OPENAI_API_KEY``, passes the
launcher's value through, as Docker Compose does). Anything else in the launcher's environment (API
keys, tokens, cloud credentials) stays out. A name that looks like a secret (SECRET_PATTERNS, e.g.
``AUTOCHEM_LLM_OPENAI_API_KEY``) is inherited only where the compose service lists it, so a secret
reaches only the service whose compose entry names it.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Iterable, Mapping

ALLOWED: tuple[str, ...] = (
    "PATH", "HOME", "USER", "LANG", "LC_*", "TZ", "TMPDIR", "LD_LIBRARY_PATH",
    "PYTHON*", "MUJOCO_GL", "AUTOCHEM_*",
)
"""Names (``fnmatch`` patterns) every service inherits from the launcher."""

SECRET_PATTERNS: tuple[str, ...] = ("*API_KEY*", "*TOKEN*", "*SECRET*", "*PASSWORD*", "*CREDENTIAL*")
"""Names that only the services listing them inherit, even where ALLOWED matches them."""


def inherited(host: Mapping[str, str], listed: Iterable[str] = ()) -> dict[str, str]:
    """The part of ``host`` a service inherits: the ALLOWED names that are not secrets, and the ``listed`` ones."""
    names = set(listed)
    return {k: v for k, v in host.items() if k in names or (_matches(k, ALLOWED) and not _matches(k, SECRET_PATTERNS))}


def _matches(name: str, patterns: tuple[str, ...]) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in patterns)
