"""Geometry of the labware's interiors, shared by the sim's liquid model and the pouring skill.

A vessel's interior is modelled as an upright cylinder of the registry's height whose radius
makes its volume up to the rim equal the registry capacity, ``r = sqrt(capacity / (pi h))``
(flasks and bottles with narrow necks behave as narrower cylinders). The skill needs the same
geometry as the lab to predict at which tilt a vessel starts to pour.
"""

from __future__ import annotations

import math

import numpy as np

from models import LabwareKind

_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)


def interior_radius_m(kind: LabwareKind) -> float:
    """The effective interior radius (m) of a vessel kind. Raises ValueError for a non-vessel."""
    if kind.capacity_ml <= 0 or kind.height_m <= 0:
        raise ValueError("not a vessel: it has no capacity")
    return math.sqrt(kind.capacity_ml * 1e-6 / (math.pi * kind.height_m))


def retained_volume_ml(radius_m: float, height_m: float, tilt_rad: float) -> float:
    """Largest volume (ml) a cylinder tilted by ``tilt_rad`` holds with its surface at the low rim.

    The surface is the plane through the low rim point; the column height above base point x
    (from the low wall across the diameter) is ``h - x tan(theta)`` where positive, integrated
    over the base chords. For small tilts (surface above the whole base) this is the closed form
    ``pi r^2 (h - r tan(theta))``; at 0 it is the capacity and at >= 90° it is 0.
    """
    if tilt_rad <= 0:
        return math.pi * radius_m**2 * height_m * 1e6
    if tilt_rad >= math.pi / 2:
        return 0.0
    r, h, t = radius_m, height_m, math.tan(tilt_rad)
    x_end = min(h / t, 2 * r)
    # x = r (1 - cos(phi)) removes the chord's square-root end singularity.
    phi_end = math.acos(max(-1.0, 1.0 - x_end / r))
    phi = (_GL_X + 1) * phi_end / 2
    x = r * (1 - np.cos(phi))
    integrand = (h - x * t) * 2 * r * r * np.sin(phi) ** 2
    return float(np.sum(_GL_W * integrand) * phi_end / 2 * 1e6)


def onset_tilt_rad(radius_m: float, height_m: float, volume_ml: float) -> float:
    """The tilt (rad) at which ``volume_ml`` starts to pour over the rim (bisection, 1e-6 rad)."""
    if volume_ml <= 0:
        return math.pi / 2
    lo, hi = 0.0, math.pi / 2
    if retained_volume_ml(radius_m, height_m, lo) <= volume_ml:
        return 0.0
    while hi - lo > 1e-6:
        mid = (lo + hi) / 2
        if retained_volume_ml(radius_m, height_m, mid) > volume_ml:
            lo = mid
        else:
            hi = mid
    return lo
