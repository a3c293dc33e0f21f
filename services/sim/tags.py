"""AprilTag 36h11 textures for the labware plates.

A plate image is the 8x8-cell marker (6x6 data cells inside a 1-cell black border) framed by a
1-cell white quiet zone, so the whole plate spans 10 cells and the black square spans 8 of them:
``plate_side_m = tag_side_m * PLATE_CELLS / MARKER_CELLS``.
"""

from __future__ import annotations

import cv2
import numpy as np

MARKER_CELLS = 8
PLATE_CELLS = 10
CELL_PX = 16
"""Texture pixels per tag cell; 16 keeps the texture sharp when a tag fills ~60 px on screen."""


def plate_side_m(tag_side_m: float) -> float:
    """Edge of the white plate that carries a tag whose black square has edge ``tag_side_m`` (m)."""
    return tag_side_m * PLATE_CELLS / MARKER_CELLS


def tag_image(tag_id: int, cell_px: int = CELL_PX) -> np.ndarray:
    """The plate texture of ``tag_id``: (10*cell_px, 10*cell_px) uint8 gray, marker centred.

    Raises ValueError when the id is outside the 36h11 dictionary (587 markers).
    """
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    n = int(dictionary.bytesList.shape[0])
    if not 0 <= tag_id < n:
        raise ValueError(f"tag id {tag_id} outside AprilTag 36h11 (0..{n - 1})")
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, MARKER_CELLS * cell_px, borderBits=1)
    return cv2.copyMakeBorder(marker, cell_px, cell_px, cell_px, cell_px, cv2.BORDER_CONSTANT, value=255)


def tag_png(tag_id: int, cell_px: int = CELL_PX) -> bytes:
    """``tag_image`` encoded as PNG bytes, for MuJoCo's ``assets`` dict."""
    ok, buf = cv2.imencode(".png", tag_image(tag_id, cell_px))
    if not ok:
        raise RuntimeError(f"PNG encoding of tag {tag_id} failed")
    return buf.tobytes()


def blank_png(cell_px: int = CELL_PX, value: int = 255) -> bytes:
    """A uniform square of the plate texture's size (the five non-tag faces of a cube texture)."""
    img = np.full((PLATE_CELLS * cell_px, PLATE_CELLS * cell_px), value, np.uint8)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
