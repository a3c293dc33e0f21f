"""AprilTag 36h11 detection and per-tag pose in one camera image.

``TagDetector.detect(image, intrinsics, tag_sides_m)`` returns one ``TagObservation`` per
registered tag it finds: the four corners, ``T_cam_tag`` from ``solvePnP`` and the distance from
the optical centre to the tag centre (the weight metric of the paper's eq. 1).

Tag frame (OpenCV ArUco's): origin at the centre of the black square, x to the marker's right,
y to the marker's top, z out of the printed face towards the viewer. The square's corners in
that frame are (-s, s), (s, s), (s, -s), (-s, -s) with s = side/2, in the detector's corner
order (top-left, top-right, bottom-right, bottom-left), which ``SOLVEPNP_IPPE_SQUARE`` requires.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from services.perception.calibration import CameraIntrinsics
from services.perception.geometry import F64, make_T

RefineName = Literal["none", "subpix", "contour", "apriltag"]

REFINE_METHODS: dict[str, int] = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}

TAG_DICTIONARY = cv2.aruco.DICT_APRILTAG_36h11

Solver = Literal["ippe_square", "ippe"]


def tag_object_points(side_m: float) -> F64:
    """(4, 3) corners of a tag's black square in the tag frame, detector order (TL, TR, BR, BL)."""
    s = side_m / 2.0
    return np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])


APRILTAG_PIXEL_CENTRE_PX = 0.5
"""OpenCV's ``CORNER_REFINE_APRILTAG`` reports corners in the AprilTag library's convention, where
a pixel's centre is at (i + 0.5, j + 0.5); OpenCV's pinhole model (and ``solvePnP``) puts it at
(i, j). On the sim's renders the apriltag corners sat +0.43/+0.36 px (x/y mean over 148 tags)
from the projected ground truth, the other methods' corners showed no common offset; subtracting
this half pixel brings the median corner error from 0.71 to 0.20 px."""


CORNER_SIGMA_PX: dict[str, float] = {"none": 2.0, "subpix": 1.5, "contour": 1.0, "apriltag": 0.3}
"""Corner noise (px) assumed per refinement method, the weight of a view's corners in the joint
reprojection fit (``refine.py``). apriltag and subpix are set from the corner errors measured on
the sim's renders (``DetectorConfig``: 0.20 px median / 0.51 px p95 against 0.89 / 7.3 px), so an
apriltag corner counts about 25 times a subpix one; none and contour were not measured on the
sim and are guesses between the two."""


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings.

    refine: corner refinement of the first pass, one of ``REFINE_METHODS``. ``apriltag`` is the
        default for the sim's renders (1280x960, sharp, 24-58 px tags): its corners were within
        0.20 px median / 0.51 px p95 of the projected ground truth (after
        ``APRILTAG_PIXEL_CENTRE_PX``), against 0.89 / 7.3 px for ``subpix``, whose window on a tag
        with 3-7 px modules reaches the data bits and pulls corners inward or outward. On the
        synthetic, blurred frames ``subpix`` does better (README); the bench's synthetic mode uses it.
    fallback: a second pass whose detections of ids the first pass missed are added, or None.
        ``apriltag`` uses its own quad detector, which finds fewer tags (148 of the 176 that either
        found on 12 sim frames); ``subpix`` recovers most of the rest, and its few bad corners are
        caught by ``max_reproj_px``.
    max_reproj_px: a pose whose RMS corner reprojection error exceeds this is dropped, since a
        solvePnP result that does not explain its own corners is not a measurement.
    """

    refine: RefineName = "apriltag"
    fallback: RefineName | None = "subpix"
    max_reproj_px: float = 1.5

    def __post_init__(self) -> None:
        for r in (self.refine, self.fallback):
            if r is not None and r not in REFINE_METHODS:
                raise ValueError(f"unknown corner refinement {r!r}; valid: {', '.join(REFINE_METHODS)}")
        if self.fallback == self.refine:
            raise ValueError(f"fallback {self.fallback!r} repeats the first pass; use None for one pass")


@dataclass(frozen=True)
class TagObservation:
    """One tag seen in one camera.

    corners_px: (4, 2) detector corners (TL, TR, BR, BL), pixels.
    T_cam_tag: (4, 4) tag pose in the camera frame (OpenCV axes), m.
    distance_m: |t(T_cam_tag)|, the distance from the optical centre to the tag centre.
    reproj_px: RMS reprojection error of the four corners under T_cam_tag, pixels.
    solver: which PnP method produced the pose (``ippe`` only when IPPE_SQUARE gave NaN).
    candidates: every finite PnP solution, best first (``candidates[0]`` is T_cam_tag); the
        fusion step may pick the second to resolve the planar-square ambiguity.
    side_m: the tag's black-square side.
    refine: the corner refinement of the pass that found it; corner_sigma_px: its assumed
        corner noise (``CORNER_SIGMA_PX``).
    """

    tag_id: int
    camera: str
    corners_px: F64
    T_cam_tag: F64
    distance_m: float
    reproj_px: float
    solver: Solver
    candidates: tuple[PoseCandidate, ...]
    side_m: float
    refine: RefineName = "apriltag"
    corner_sigma_px: float = CORNER_SIGMA_PX["apriltag"]


@dataclass
class DetectionStats:
    """Counters of one ``detect`` call: what was found and what was dropped, and why."""

    found: int = 0
    unregistered_ids: list[int] = field(default_factory=list)
    duplicate_ids: list[int] = field(default_factory=list)
    dropped_reproj: list[int] = field(default_factory=list)
    dropped_nan: list[int] = field(default_factory=list)
    ippe_fallbacks: int = 0
    fallback_ids: list[int] = field(default_factory=list)
    detect_ms: float = 0.0


@dataclass(frozen=True)
class PoseCandidate:
    """One PnP solution: T_cam_tag (4, 4), its RMS corner reprojection error (px), its solver."""

    T_cam_tag: F64
    reproj_px: float
    solver: Solver


def solve_tag_pose(corners_px: F64, side_m: float, K: F64, D: F64) -> list[PoseCandidate]:
    """The PnP solutions for the four detector corners (4, 2) px of a square tag of ``side_m``,
    best reprojection first (a planar square has two: IPPE's mirror ambiguity, which on a small
    tag can explain the corners almost equally well).

    IPPE_SQUARE first; OpenCV 5.1 can return ok=True with NaN rvec/tvec for corners symmetric
    about the principal point column (DEPENDENCIES.md, section 6), so non-finite solutions are
    dropped and, if none is left, plain IPPE is tried. Returns [] when neither gives one.
    """
    obj = tag_object_points(side_m)
    img = np.ascontiguousarray(corners_px, dtype=np.float64).reshape(4, 1, 2)
    solvers: tuple[tuple[int, Solver], ...] = (
        (cv2.SOLVEPNP_IPPE_SQUARE, "ippe_square"),
        (cv2.SOLVEPNP_IPPE, "ippe"),
    )
    for flag, name in solvers:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, D, flags=flag)
        out: list[PoseCandidate] = []
        for k in range(n):
            rvec, tvec = np.asarray(rvecs[k], dtype=np.float64), np.asarray(tvecs[k], dtype=np.float64)
            if not (np.isfinite(rvec).all() and np.isfinite(tvec).all()) or tvec.reshape(3)[2] <= 0:
                continue
            R, _ = cv2.Rodrigues(rvec)
            T = make_T(np.asarray(R, dtype=np.float64), tvec.reshape(3))
            out.append(PoseCandidate(T, reprojection_rms_px(corners_px, side_m, T, K, D), name))
        if out:
            return sorted(out, key=lambda c: c.reproj_px)
    return []


def reprojection_rms_px(corners_px: F64, side_m: float, T_cam_tag: F64, K: F64, D: F64) -> float:
    """RMS distance in pixels between the corners (4, 2) and the tag square projected by T_cam_tag."""
    rvec, _ = cv2.Rodrigues(T_cam_tag[:3, :3])
    proj, _ = cv2.projectPoints(tag_object_points(side_m), rvec, T_cam_tag[:3, 3], K, D)
    diff = proj.reshape(4, 2) - np.asarray(corners_px).reshape(4, 2)
    return float(np.sqrt(np.mean(np.sum(diff * diff, axis=1))))


class TagDetector:
    """AprilTag 36h11 detector. Build once (it holds the OpenCV detector), call per frame."""

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        passes: list[RefineName] = [self.config.refine] + ([self.config.fallback] if self.config.fallback else [])
        self._passes: list[tuple[RefineName, cv2.aruco.ArucoDetector]] = []
        for name in passes:
            params = cv2.aruco.DetectorParameters()
            params.cornerRefinementMethod = REFINE_METHODS[name]
            det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(TAG_DICTIONARY), params)
            self._passes.append((name, det))

    def _quads(self, gray: np.ndarray, st: DetectionStats) -> dict[int, tuple[F64, RefineName]]:
        """{tag id: ((4, 2) corners in OpenCV's pixel convention, the pass's refinement)} over the
        passes, first pass first.
        An id decoded twice within one pass is dropped (at most one quad is the real tag and
        nothing says which), and a later pass does not bring it back."""
        out: dict[int, tuple[F64, RefineName]] = {}
        banned: set[int] = set()
        for name, det in self._passes:
            corners, ids, _ = det.detectMarkers(gray)
            if ids is None:
                continue
            flat = [int(i) for i in ids.reshape(-1)]
            for c, tag_id in zip(corners, flat, strict=True):
                if flat.count(tag_id) > 1:
                    banned.add(tag_id)
                    if tag_id not in st.duplicate_ids:
                        st.duplicate_ids.append(tag_id)
                    continue
                if tag_id in out or tag_id in banned:
                    continue
                c2 = np.asarray(c, dtype=np.float64).reshape(4, 2)
                if name == "apriltag":
                    c2 = c2 - APRILTAG_PIXEL_CENTRE_PX
                out[tag_id] = (c2, name)
                if name != self.config.refine:
                    st.fallback_ids.append(tag_id)
        return out

    def detect(
        self,
        image: np.ndarray,
        intrinsics: CameraIntrinsics,
        tag_sides_m: Mapping[int, float],
        camera: str = "",
        stats: DetectionStats | None = None,
        color: Literal["rgb", "bgr"] = "bgr",
    ) -> list[TagObservation]:
        """Tags of the registry seen in ``image``.

        image: (H, W) uint8 grey, or (H, W, 3) uint8 in ``color`` order, of the size the
            intrinsics state (the sim's frames are ``rgb``; OpenCV's own images are ``bgr``).
        tag_sides_m: black-square side in m of every registered tag id; other ids are ignored
            (and listed in ``stats.unregistered_ids``).
        Returns the observations sorted by tag id. Raises ValueError on a wrong image size.
        """
        st = stats if stats is not None else DetectionStats()
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY if color == "rgb" else cv2.COLOR_BGR2GRAY)
        if image.shape != (intrinsics.height_px, intrinsics.width_px):
            raise ValueError(
                f"camera {camera!r}: image is {image.shape[1]}x{image.shape[0]} px, "
                f"calibration says {intrinsics.width_px}x{intrinsics.height_px}"
            )
        t0 = time.perf_counter()
        K, D = intrinsics.K(), intrinsics.D()
        out: list[TagObservation] = []
        for tag_id, (c2, refine) in self._quads(image, st).items():
            if tag_id not in tag_sides_m:
                st.unregistered_ids.append(tag_id)
                continue
            side = float(tag_sides_m[tag_id])
            cands = solve_tag_pose(c2, side, K, D)
            if not cands:
                st.dropped_nan.append(tag_id)
                continue
            best = cands[0]
            st.ippe_fallbacks += best.solver == "ippe"
            if best.reproj_px > self.config.max_reproj_px:
                st.dropped_reproj.append(tag_id)
                continue
            ok = tuple(c for c in cands if c.reproj_px <= self.config.max_reproj_px)
            out.append(
                TagObservation(
                    tag_id=tag_id,
                    camera=camera,
                    corners_px=c2,
                    T_cam_tag=best.T_cam_tag,
                    distance_m=float(np.linalg.norm(best.T_cam_tag[:3, 3])),
                    reproj_px=best.reproj_px,
                    solver=best.solver,
                    candidates=ok,
                    side_m=side,
                    refine=refine,
                    corner_sigma_px=CORNER_SIGMA_PX[refine],
                )
            )
        st.found = len(out)
        st.detect_ms = (time.perf_counter() - t0) * 1e3
        out.sort(key=lambda o: o.tag_id)
        return out
