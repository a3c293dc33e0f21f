"""``python -m services.skills``: the skill library as a service (see ``services/skills/service.py``)."""

from __future__ import annotations

import sys

from services.runtime import run_service
from services.skills.service import setup


def main() -> int:
    return run_service("skills", setup, summary="the skill library: trajectories, pouring on the scale, tool "
                       "changes, stirring and heating, each an action")


if __name__ == "__main__":
    sys.exit(main())
