"""The camera calibration file: the sim writes it, perception reads it, as a real lab's calibration.

One camera per entry: K (3x3 OpenCV pinhole matrix, pixels, row 0 at the top), distortion
coefficients, and T_base_cam (4x4 pose of the OpenCV camera frame, x right, y down, z forward, in
the arm base frame, metres). A file, not a bus message, but a contract between two services all
the same, so it lives here.
"""

from __future__ import annotations

import msgspec


class MatrixCameraCalibration(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One camera: K and T_base_cam as nested lists, ``dist`` as a flat list."""

    name: str
    width_px: int
    height_px: int
    K: list[list[float]]
    dist: list[float]
    T_base_cam: list[list[float]]
    rate_hz: float


class CalibrationFile(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """``{"doc": ..., "cameras": [MatrixCameraCalibration, ...]}``."""

    doc: str
    cameras: list[MatrixCameraCalibration]
