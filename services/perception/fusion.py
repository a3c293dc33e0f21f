"""Two-camera fusion of tag poses in the arm base frame (paper, Section III-C1, eqs. 1-2).

Per camera ``T_base_tag = T_base_cam @ T_cam_tag`` and ``d = |t(T_cam_tag)|`` (eq. 1). With two
valid views the translation is fused with inverse-square-distance weights and the rotation by
SLERP at the second weight (eq. 2); one valid view is used directly. Two views that disagree by
more than ``FusionConfig``'s thresholds are rejected with a typed reason: averaging a wrong view
into a right one gives a pose that is wrong in a way nothing downstream can detect.

Fusion methods (``FUSION_METHODS``):
- ``eq2``: the paper's rule for translation and rotation.
- ``triangulate``: rotation as eq. 2; translation is the midpoint of closest approach of the two
  camera rays through the tag centre. A single tag's PnP pose is precise across the viewing ray
  and poor along it (the depth comes from the tag's apparent size, a fraction of a pixel on a
  small tag); two rays from cameras about 60 degrees apart fix the point by their precise
  directions alone. Rays closer than ``min_ray_angle_deg`` to parallel fall back to eq. 2.
- ``reprojection`` (default): ``triangulate``'s pose as the start, then the 6-DoF tag pose that
  minimises the joint corner reprojection error of both views, each view's corners weighted by
  their noise (``refine.refine_pose``). SLERP's weight says nothing about which view's rotation
  is better; the corners do: a tag seen at a grazing angle, or through the subpix fallback's
  worse corners, pulls the fit less. The World State then fits the same error under the upright
  support prior (``world_state.WorldStateConfig``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from services.perception.detect import TagObservation
from services.perception.geometry import F64, R_to_quat, inv_T, make_T, quat_to_R, rot_angle_deg, slerp
from services.perception.refine import ViewCorners, refine_pose

EPS = 1e-6
"""The paper's regularisation constant in eq. 2 (m^-2), which keeps the weights finite."""


@dataclass(frozen=True)
class ViewPose:
    """One camera's estimate of one tag, in the base frame.

    T_base_tag: (4, 4), the chosen PnP solution; candidates: (K, 4, 4) every plausible solution
        (K = 1 or 2, the planar ambiguity), ``T_base_tag`` among them;
    distance_m: eq. 1's d_c; cam_position_m: (3,) optical centre in base;
    corner_rays: (4, 3) unit rays in base from the optical centre through the four corners
        (TL, TR, BR, BL); side_m: the tag's side; corners: the same corners as measurements
        for the joint reprojection refinement (``refine.py``), None when not built from a
        detection.
    """

    camera: str
    tag_id: int
    T_base_tag: F64
    distance_m: float
    cam_position_m: F64
    candidates: F64
    corner_rays: F64
    side_m: float
    corners: ViewCorners | None = None

    def with_candidate(self, k: int) -> ViewPose:
        """The same view with candidate k as its pose."""
        T = self.candidates[k]
        return dataclasses.replace(
            self, T_base_tag=T, distance_m=float(np.linalg.norm(T[:3, 3] - self.cam_position_m))
        )


def view_pose(obs: TagObservation, T_base_cam: F64, K: F64, D: F64) -> ViewPose:
    """Eq. 1: chain the fixed extrinsic ``T_base_cam`` (4, 4) with the detected ``T_cam_tag``.

    K (3, 3), D (N,): the camera's intrinsics, to turn the corners into rays.
    """
    und = cv2.undistortPoints(obs.corners_px.reshape(4, 1, 2), K, D).reshape(4, 2)
    rays_cam = np.c_[und, np.ones(4)]
    rays = (T_base_cam[:3, :3] @ rays_cam.T).T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    cands = np.stack([T_base_cam @ c.T_cam_tag for c in obs.candidates])
    return ViewPose(
        camera=obs.camera,
        tag_id=obs.tag_id,
        T_base_tag=T_base_cam @ obs.T_cam_tag,
        distance_m=obs.distance_m,
        cam_position_m=T_base_cam[:3, 3].copy(),
        candidates=cands,
        corner_rays=rays,
        side_m=obs.side_m,
        corners=ViewCorners(
            camera=obs.camera,
            T_cam_base=inv_T(T_base_cam),
            corners_n=np.asarray(und, dtype=np.float64),
            f_px=float(np.sqrt(K[0, 0] * K[1, 1])),
            sigma_px=obs.corner_sigma_px,
        ),
    )


def inverse_square_weights(distances_m: Sequence[float], eps: float = EPS) -> F64:
    """Eq. 2: W_c = d_c^-2 / (sum_j d_j^-2 + eps), shape (N,).

    The closer camera gets the larger weight because a tag's pixel size, and so the precision
    of its pose, falls with distance. The eps makes the weights sum to slightly under 1
    (by eps / sum d^-2, about 5e-7 at 1 m), as in the paper.
    """
    d = np.asarray(distances_m, dtype=np.float64)
    if d.ndim != 1 or d.size == 0 or (d <= 0).any():
        raise ValueError(f"distances must be a non-empty list of positive numbers, got {distances_m!r}")
    inv = d**-2
    return inv / (inv.sum() + eps)


def upright_error_deg(T_base_tag: F64) -> float:
    """Angle in degrees between the tag's y axis (its "up", the object's +z when mounted as the
    registry says) and base +z."""
    return math.degrees(math.acos(max(-1.0, min(1.0, float(T_base_tag[2, 1])))))


def resolve_single(view: ViewPose, upright_prior: bool) -> ViewPose:
    """Pick one view's PnP candidate: the best reprojection, or with ``upright_prior`` the
    candidate whose tag stands most nearly upright. The prior holds because every tag is
    mounted upright on labware that stands on the table between manipulations (the workflow
    only sets vessels down upright); the mirror solution of a small tag is typically tilted
    by tens of degrees while reprojecting within a tenth of a pixel of the true one."""
    if not upright_prior or len(view.candidates) < 2:
        return view
    k = int(np.argmin([upright_error_deg(T) for T in view.candidates]))
    return view.with_candidate(k)


def resolve_pair(a: ViewPose, b: ViewPose) -> tuple[ViewPose, ViewPose]:
    """Pick the candidates of two views that agree best in rotation (the true solutions agree;
    the mirror solutions of the two cameras are mirrored about different rays, so they do not)."""
    pairs = [(i, j) for i in range(len(a.candidates)) for j in range(len(b.candidates))]
    gaps = [rot_angle_deg(a.candidates[i][:3, :3], b.candidates[j][:3, :3]) for i, j in pairs]
    i, j = pairs[int(np.argmin(gaps))]
    return a.with_candidate(i), b.with_candidate(j)


def triangulate_rays(o1: F64, u: F64, o2: F64, v: F64) -> tuple[F64, float]:
    """Midpoint of the closest approach of rays o1 + s u and o2 + k v (unit u, v), and the gap
    between the rays there (m). Raises ValueError for parallel rays."""
    c = float(u @ v)
    if 1 - c * c < 1e-12:
        raise ValueError("triangulate_rays: the rays are parallel")
    r = o2 - o1
    s = (float(r @ u) - c * float(r @ v)) / (1 - c * c)
    k = (c * float(r @ u) - float(r @ v)) / (1 - c * c)
    p1, p2 = o1 + s * u, o2 + k * v
    return (p1 + p2) / 2, float(np.linalg.norm(p1 - p2))


def kabsch(model: F64, measured: F64) -> tuple[F64, F64]:
    """Rotation (3, 3) and translation (3,) minimising sum |R model_i + t - measured_i|^2
    for (N, 3) point sets (no scale)."""
    mc, pc = model.mean(axis=0), measured.mean(axis=0)
    Hm = (model - mc).T @ (measured - pc)
    U, _, Vt = np.linalg.svd(Hm)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, pc - R @ mc


FusionMethod = Literal["eq2", "triangulate", "reprojection"]


@dataclass(frozen=True)
class FusionConfig:
    """method: one of ``FUSION_METHODS``.
    max_pos_disagreement_m: two views whose tag positions differ by more than this are rejected
        (for ``triangulate``: whose corner rays pass further apart than this). 15 mm is several
        times the expected error of a resolvable tag and less than half a vial's diameter.
    max_rot_disagreement_deg: the same for orientation, 10 degrees: on the sim's renders a single
        view's rotation error reaches about 3 degrees for the small, oblique tags in the storage
        strips, so two good views can differ by 6 degrees (5 of 1,000 objects were rejected at 5.0-6.3
        degrees with a 5 degree threshold, and one halted an end-to-end run); 10 degrees still rejects a
        flipped planar-ambiguity solution, which is off by tens of degrees.
    upright_prior: resolve a single view's planar ambiguity by the tag's upright mounting.
    upright_outlier_deg: with ``upright_prior``, of two views that disagree in rotation, one with no
        PnP candidate within this of upright is set aside when the other has one and their
        positions agree: the pose is the upright view's alone. Seen on the sim: a grazing view whose
        one surviving candidate was 104 degrees from upright against the other camera's 0.2 degree
        one stopped a run (its box had not moved). 20 degrees is above a good view's error (about 3)
        plus a carried vessel's tilt (5), and below a planar-ambiguity flip's tens of degrees.
    min_ray_angle_deg: ``triangulate`` falls back to eq. 2 below this angle between the rays (deg).
    eps: eq. 2's regulariser, m^-2 (the paper's ``EPS``).
    """

    method: FusionMethod = "reprojection"
    max_pos_disagreement_m: float = 0.015
    max_rot_disagreement_deg: float = 10.0
    upright_prior: bool = True
    upright_outlier_deg: float = 20.0
    min_ray_angle_deg: float = 10.0
    eps: float = EPS

    def __post_init__(self) -> None:
        if self.method not in FUSION_METHODS:
            raise ValueError(f"unknown fusion method {self.method!r}; valid: {', '.join(FUSION_METHODS)}")


@dataclass(frozen=True)
class FusedTag:
    """A validated tag pose. cameras/weights: the views used and their eq. 2 weights;
    the disagreement fields are 0 for a single view; method: ``single`` or the fusion method;
    ray_origin_m: (3,) the camera's optical centre for a single view (None when fused), so
    that a consumer with a prior on the tag's height can re-place it along the viewing ray;
    view_rays: per view used, (optical centre (3,), that view's PnP tag centre (3,)) in base,
    in ``cameras`` order: the viewing rays, for the same prior with two views; views: each
    view's corner measurements (``cameras`` order), for the joint reprojection refinement;
    set_aside: the camera whose view was left out as an upright outlier
    (``FusionConfig.upright_outlier_deg``), or ""."""

    tag_id: int
    T_base_tag: F64
    cameras: tuple[str, ...]
    weights: tuple[float, ...]
    pos_disagreement_m: float
    rot_disagreement_deg: float
    method: str
    ray_origin_m: F64 | None = None
    view_rays: tuple[tuple[F64, F64], ...] = ()
    views: tuple[ViewCorners, ...] = ()
    set_aside: str = ""


RejectReason = Literal["views_disagree_position", "views_disagree_rotation"]


@dataclass(frozen=True)
class FusionRejected:
    """A tag whose two views could not be fused, with the reason and the measured disagreement."""

    tag_id: int
    reason: RejectReason
    cameras: tuple[str, ...]
    pos_disagreement_m: float
    rot_disagreement_deg: float

    @property
    def message(self) -> str:
        return (
            f"tag {self.tag_id}: cameras {' and '.join(self.cameras)} disagree by "
            f"{self.pos_disagreement_m * 1e3:.1f} mm and {self.rot_disagreement_deg:.1f} deg "
            f"({self.reason})"
        )


def _fuse_eq2(a: ViewPose, b: ViewPose, w: F64, cfg: FusionConfig) -> tuple[F64, float]:
    t = w[0] * a.T_base_tag[:3, 3] + w[1] * b.T_base_tag[:3, 3]
    return t, float(np.linalg.norm(a.T_base_tag[:3, 3] - b.T_base_tag[:3, 3]))


def _fuse_triangulate(a: ViewPose, b: ViewPose, w: F64, cfg: FusionConfig) -> tuple[F64, float]:
    """Triangulate the four corners from the two views' rays; the tag centre is their mean
    (the square's centre). The disagreement is the largest gap between paired rays."""
    c = float(np.clip(np.mean(np.sum(a.corner_rays * b.corner_rays, axis=1)), -1.0, 1.0))
    if math.degrees(math.acos(abs(c))) < cfg.min_ray_angle_deg:
        return _fuse_eq2(a, b, w, cfg)
    pts, gaps = [], []
    for k in range(4):
        p, g = triangulate_rays(a.cam_position_m, a.corner_rays[k], b.cam_position_m, b.corner_rays[k])
        pts.append(p)
        gaps.append(g)
    return np.mean(pts, axis=0), max(gaps)


FUSION_METHODS: dict[str, Callable[[ViewPose, ViewPose, F64, FusionConfig], tuple[F64, float]]] = {
    "eq2": _fuse_eq2,
    "triangulate": _fuse_triangulate,
    "reprojection": _fuse_triangulate,
}
"""Translation rules: (view 1, view 2, eq. 2 weights (2,), config) -> (t (3,) m, disagreement m).
``reprojection`` starts from ``triangulate``'s and refines the whole pose (``fuse_views``)."""


def _single(view: ViewPose, cfg: FusionConfig, set_aside: str = "") -> FusedTag:
    v = resolve_single(view, cfg.upright_prior)
    return FusedTag(
        tag_id=v.tag_id,
        T_base_tag=v.T_base_tag.copy(),
        cameras=(v.camera,),
        weights=(1.0,),
        pos_disagreement_m=0.0,
        rot_disagreement_deg=0.0,
        method="single",
        ray_origin_m=v.cam_position_m.copy(),
        view_rays=((v.cam_position_m.copy(), v.T_base_tag[:3, 3].copy()),),
        views=() if v.corners is None else (v.corners,),
        set_aside=set_aside,
    )


def fuse_views(views: Sequence[ViewPose], cfg: FusionConfig = FusionConfig()) -> FusedTag | FusionRejected:
    """Fuse the valid views (1 or 2, of one tag). Raises ValueError for 0 or more than 2 views
    (eq. 2 is written for the lab's two cameras) or for views of different tags."""
    if not 1 <= len(views) <= 2:
        raise ValueError(f"fusion takes 1 or 2 views of a tag, got {len(views)}")
    if len({v.tag_id for v in views}) != 1 or len({v.camera for v in views}) != len(views):
        raise ValueError(
            f"views must be of one tag from distinct cameras: {[(v.camera, v.tag_id) for v in views]}"
        )
    if len(views) == 1:
        return _single(views[0], cfg)
    a, b = resolve_pair(views[0], views[1])
    rot_gap = rot_angle_deg(a.T_base_tag[:3, :3], b.T_base_tag[:3, :3])
    w = inverse_square_weights([a.distance_m, b.distance_m], cfg.eps)
    t, pos_gap = FUSION_METHODS[cfg.method](a, b, w, cfg)
    cams = (a.camera, b.camera)
    if pos_gap > cfg.max_pos_disagreement_m:
        return FusionRejected(a.tag_id, "views_disagree_position", cams, pos_gap, rot_gap)
    if rot_gap > cfg.max_rot_disagreement_deg:
        upright = [min(upright_error_deg(T) for T in v.candidates) <= cfg.upright_outlier_deg for v in (a, b)]
        if cfg.upright_prior and upright.count(True) == 1:
            keep, drop = (a, b) if upright[0] else (b, a)
            return _single(keep, cfg, set_aside=drop.camera)
        return FusionRejected(a.tag_id, "views_disagree_rotation", cams, pos_gap, rot_gap)
    q = slerp(R_to_quat(a.T_base_tag[:3, :3]), R_to_quat(b.T_base_tag[:3, :3]), float(w[1]))
    T = make_T(quat_to_R(q), t)
    corners = tuple(v.corners for v in (a, b) if v.corners is not None)
    if cfg.method == "reprojection" and len(corners) == 2:
        T = refine_pose(T, a.side_m, corners)
    return FusedTag(
        tag_id=a.tag_id,
        T_base_tag=T,
        cameras=cams,
        weights=(float(w[0]), float(w[1])),
        pos_disagreement_m=pos_gap,
        rot_disagreement_deg=rot_gap,
        method=cfg.method,
        view_rays=tuple((v.cam_position_m.copy(), v.T_base_tag[:3, 3].copy()) for v in (a, b)),
        views=corners,
    )


@dataclass(frozen=True)
class CameraModel:
    """What fusion needs of one camera: T_base_cam (4, 4), K (3, 3), D (N,)."""

    T_base_cam: F64
    K: F64
    D: F64


def fuse_cameras(
    observations: Mapping[str, Sequence[TagObservation]],
    cameras: Mapping[str, CameraModel],
    cfg: FusionConfig = FusionConfig(),
) -> dict[int, FusedTag | FusionRejected]:
    """Fuse every tag seen by any camera.

    observations: {camera: its observations}; cameras: {camera: its model}.
    Returns {tag id: fused pose or rejection}; a tag no camera saw is absent.
    """
    by_tag: dict[int, list[ViewPose]] = {}
    for cam in sorted(observations):
        if cam not in cameras:
            raise ValueError(f"no calibration for camera {cam!r}; known: {', '.join(sorted(cameras))}")
        m = cameras[cam]
        for obs in observations[cam]:
            by_tag.setdefault(obs.tag_id, []).append(view_pose(obs, m.T_base_cam, m.K, m.D))
    return {tag: fuse_views(views, cfg) for tag, views in sorted(by_tag.items())}
