"""The planner service: ``python -m services.planner`` (configuration: services/planner/service.py)."""

from __future__ import annotations

from services.planner.service import setup
from services.runtime import run_service


def main() -> int:
    return run_service("planner", setup)


if __name__ == "__main__":
    raise SystemExit(main())
