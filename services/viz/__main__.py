"""``python -m services.viz``: the lab as Foxglove messages on ``viz/*`` (``services/viz/service.py``)."""

from __future__ import annotations

import sys

from services.viz.service import main

if __name__ == "__main__":
    sys.exit(main())
