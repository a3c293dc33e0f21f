"""Synthetic camera frames with known ground truth, for tests and the benchmark.

Not used by the perception core: it stands in for the sim's renders until those exist. A scene
is a set of labware poses ``T_base_obj``; each camera frame is rendered by painting every object
far to near as a flat grey silhouette of its primitive, then its tag (36h11 marker from
``cv2.aruco.generateImageMarker`` with a white quiet zone) warped onto the projected tag plane
with ``cv2.warpPerspective``. Rendering is supersampled ``ss`` times and box-filtered down,
like a camera's pixel integration, then blurred and given Gaussian noise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from models import CELLS, Labware, LabwareKind, Layout, load_labware, load_layout
from services.perception.calibration import CameraCalibration, CameraIntrinsics
from services.perception.detect import TAG_DICTIONARY
from services.perception.geometry import F64, axis_angle_R, inv_T, make_T
from services.perception.tags import DEFAULT_STANDOFF_M, T_obj_tag

_DICT = cv2.aruco.getPredefinedDictionary(TAG_DICTIONARY)
_CELL_PX = 24


@dataclass(frozen=True)
class RenderConfig:
    """ss: supersampling factor (the scene is rendered at ss times the output resolution and
    box-filtered down); quiet_cells: white margin around the black square, in marker cells (the square
    is 8 cells); blur_sigma_px (px) and noise_std (grey levels of 0..255) are applied at the output
    resolution; background: the grey level (0..255) of the canvas around the tags."""

    ss: int = 4
    quiet_cells: float = 1.0
    blur_sigma_px: float = 0.5
    noise_std: float = 2.0
    background: int = 110


def _marker_image(tag_id: int, quiet_cells: float) -> tuple[np.ndarray, float]:
    """The marker with its quiet zone (uint8) and the ratio of the image's side to the black square's."""
    black = cv2.aruco.generateImageMarker(_DICT, tag_id, 8 * _CELL_PX, borderBits=1)
    q = int(round(quiet_cells * _CELL_PX))
    img = cv2.copyMakeBorder(black, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    return img, img.shape[0] / black.shape[0]


def _project(K: F64, T_cam_x: F64, pts_x: F64) -> tuple[F64, F64]:
    """Pixels (N, 2) and depths (N,) of points (N, 3) given in frame x."""
    p = (T_cam_x[:3, :3] @ pts_x.T).T + T_cam_x[:3, 3]
    z = p[:, 2]
    uv = (K @ p.T).T
    return uv[:, :2] / uv[:, 2:3], z


def _primitive_points(kind: LabwareKind) -> F64:
    """(N, 3) points on the primitive's outline in the object frame (silhouette = their hull)."""
    if kind.primitive == "cylinder":
        a = np.linspace(0, 2 * math.pi, 48, endpoint=False)
        ring = np.stack([kind.radius_m * np.cos(a), kind.radius_m * np.sin(a)], axis=1)
        h = kind.height_m / 2
        return np.concatenate([np.c_[ring, np.full(48, -h)], np.c_[ring, np.full(48, h)]])
    sx, sy, sz = (s / 2 for s in kind.size_m)
    return np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])


def render_view(
    cam: CameraCalibration,
    objects: Mapping[str, F64],
    labware: Labware,
    rng: np.random.Generator,
    cfg: RenderConfig = RenderConfig(),
    standoff_m: float = DEFAULT_STANDOFF_M,
    hide_tags: Iterable[str] = (),
) -> np.ndarray:
    """One (H, W) uint8 grey frame of ``objects`` ({object id: T_base_obj (4, 4)}).

    hide_tags: objects whose tag is covered by a dark occluder in this view (an arm in the way).
    """
    intr: CameraIntrinsics = cam.intrinsics
    s = cfg.ss
    W, H = intr.width_px * s, intr.height_px * s
    # Pixel centres of the output map to ss*u + (ss-1)/2 on the supersampled canvas.
    K = np.array(
        [[intr.fx * s, 0, intr.cx * s + (s - 1) / 2], [0, intr.fy * s, intr.cy * s + (s - 1) / 2], [0, 0, 1]]
    )
    T_cam_base = inv_T(cam.T())
    canvas = np.full((H, W), float(cfg.background), dtype=np.float32)
    hidden = set(hide_tags)
    order = sorted(objects, key=lambda o: -float(np.linalg.norm((T_cam_base @ objects[o])[:3, 3])))
    for obj in order:
        kind = labware.kinds[labware.kind_of(obj)]
        T_cam_obj = T_cam_base @ objects[obj]
        uv, z = _project(K, T_cam_obj, _primitive_points(kind))
        if (z <= 0.05).any():
            continue
        hull = cv2.convexHull(np.round(uv * 16).astype(np.int32))
        cv2.fillConvexPoly(
            canvas, hull, color=float(150 + 20 * (sum(map(ord, obj)) % 3)), lineType=cv2.LINE_AA, shift=4
        )
        T_cam_tag = T_cam_obj @ T_obj_tag(kind, standoff_m)
        if T_cam_tag[:3, 2] @ T_cam_tag[:3, 3] >= 0:  # tag faces away from the camera
            continue
        marker, ratio = _marker_image(labware.instances[obj], cfg.quiet_cells)
        n = marker.shape[0]
        L = kind.tag_side_m * ratio / 2
        quad = np.array([[-L, L, 0], [L, L, 0], [L, -L, 0], [-L, -L, 0]])
        dst, _ = _project(K, T_cam_tag, quad)
        src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
        x0, y0 = np.floor(dst.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(dst.max(axis=0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
        if x1 <= x0 or y1 <= y0:
            continue
        Hm = cv2.getPerspectiveTransform(src.astype(np.float32), (dst - [x0, y0]).astype(np.float32))
        size = (x1 - x0, y1 - y0)
        warped = cv2.warpPerspective(marker.astype(np.float32), Hm, size, flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.ones_like(marker, dtype=np.float32), Hm, size, flags=cv2.INTER_LINEAR)
        roi = canvas[y0:y1, x0:x1]
        roi[:] = roi * (1 - mask) + warped * mask
        if obj in hidden:
            c = dst.mean(axis=0)
            r = 0.8 * float(np.abs(dst - c).max())
            cv2.rectangle(canvas, (int(c[0] - r), int(c[1] - r)), (int(c[0] + r), int(c[1] + r)), 40.0, -1)
    img = cv2.resize(canvas, (intr.width_px, intr.height_px), interpolation=cv2.INTER_AREA)
    if cfg.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma_px)
    if cfg.noise_std > 0:
        img = img + np.asarray(rng.normal(0.0, cfg.noise_std, img.shape), dtype=np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def object_pose_on_table(
    kind: LabwareKind, x: float, y: float, yaw_rad: float, support_z_m: float = 0.0
) -> F64:
    """T_base_obj of an upright object standing at (x, y) on a surface at ``support_z_m``."""
    return make_T(axis_angle_R((0, 0, 1), yaw_rad), (x, y, support_z_m + kind.full_height_m / 2))


def support_height_m(layout: Layout, cell: str | None) -> float:
    """Top of whatever stands in a cell (the scale, the stirrer), or the table top."""
    for eq in layout.equipment.values():
        if eq.cell == cell:
            return float(eq.size_m[2])
    return 0.0


def random_scene(
    seed: int,
    n_objects: int = 6,
    yaw_range_deg: float = 20.0,
    jitter_m: float = 0.02,
    labware: Labware | None = None,
    layout: Layout | None = None,
) -> tuple[dict[str, F64], dict[str, str]]:
    """A seeded scene: ``n_objects`` labware items, each in a different free grid cell.

    Each object stands upright, centred within ``jitter_m`` of its cell's centre, its tag
    facing base +x (towards the cameras) within ``yaw_range_deg``. Returns
    ({object id: T_base_obj}, {object id: cell}).
    """
    lw = labware or load_labware()
    lay = layout or load_layout()
    rng = np.random.default_rng(seed)
    objs = [str(o) for o in rng.choice(sorted(lw.instances), size=n_objects, replace=False)]
    cells = [str(c) for c in rng.choice(list(CELLS), size=n_objects, replace=False)]
    poses: dict[str, F64] = {}
    where: dict[str, str] = {}
    for obj, cell in zip(objs, cells, strict=True):
        kind = lw.kinds[lw.kind_of(obj)]
        cx, cy = lay.grid.centre(cell)
        x, y = cx + rng.uniform(-jitter_m, jitter_m), cy + rng.uniform(-jitter_m, jitter_m)
        yaw = math.radians(rng.uniform(-yaw_range_deg, yaw_range_deg))
        poses[obj] = object_pose_on_table(kind, x, y, yaw, support_height_m(lay, cell))
        where[obj] = cell
    return poses, where
