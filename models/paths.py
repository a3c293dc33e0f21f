"""Joint-space polylines, shared by the sim (``PathVelocity``) and the pouring skill."""

from __future__ import annotations

import numpy as np


def nearest_on_path(path: np.ndarray, q: np.ndarray) -> float:
    """The path parameter s (in points, fractional: 0 at the first, n - 1 at the last) of the point
    of the polyline ``path`` (n, 6) nearest ``q`` (6,)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(((q - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-18), 0.0, 1.0)
    d = np.linalg.norm(a + t[:, None] * ab - q, axis=1)
    k = int(d.argmin())
    return float(k + t[k])
