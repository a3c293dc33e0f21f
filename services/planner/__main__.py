"""The planner service: ``python -m services.planner`` (configuration: services/planner/service.py)."""

from __future__ import annotations

from services.planner.service import ENVIRONMENT, setup
from services.runtime import run_service


def main() -> int:
    return run_service("planner", setup, summary="batched differentiable motion planning: lab/planner/rpc/plan",
                       variables=ENVIRONMENT)


if __name__ == "__main__":
    raise SystemExit(main())
