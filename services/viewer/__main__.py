"""``python -m services.viewer``: the live Foxglove WebSocket view (``services/viewer/bridge.py``)."""

from __future__ import annotations

import sys

from services.viewer.bridge import main

if __name__ == "__main__":
    sys.exit(main())
