"""``python -m services.perception``: the perception service (see ``services/perception/service.py``)."""

from __future__ import annotations

import sys

from services.perception.service import ENVIRONMENT, setup
from services.runtime import run_service


def main() -> int:
    return run_service("perception", setup, summary="AprilTags on two cameras, fused into World States; "
                       "filtered scale and temperature", variables=ENVIRONMENT)


if __name__ == "__main__":
    sys.exit(main())
