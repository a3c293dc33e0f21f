"""The two fixed cameras: intrinsics from fovy, extrinsics from the model, calibration file, rendering.

Conventions (what perception reads from the calibration file):
- ``K`` is the OpenCV pinhole matrix of an image whose row 0 is the top: ``fy = (H/2)/tan(fovy/2)``,
  ``fx = fy`` (square pixels), ``cx = (W-1)/2``, ``cy = (H-1)/2``; no distortion.
- ``T_base_cam`` is the pose of the *OpenCV* camera frame (x right, y down, z forward along the
  optical axis) in the arm base frame (= the MuJoCo world). MuJoCo's own camera frame has y up
  and looks along -z, so ``R_base_cam = cam_xmat @ diag(1, -1, -1)``.
- Tag frame (``T_obj_tag``, see ``tag_pose_in_object``): origin at the black square's centre,
  x to the viewer's right, y up, z out of the tag; OpenCV corner order TL, TR, BR, BL is
  (-s, s), (s, s), (s, -s), (-s, -s) with s = tag_side_m / 2.
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass

import msgspec
import mujoco
import numpy as np

from models import load_labware
from schemas.calibration import CalibrationFile, MatrixCameraCalibration
from services.sim.scene import TAG_PLATE_HALF_THICK_M

CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Intrinsics:
    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """(3, 3) OpenCV camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def intrinsics_from_fovy(width_px: int, height_px: int, fovy_deg: float) -> Intrinsics:
    """Pinhole intrinsics of a MuJoCo camera with vertical field of view ``fovy_deg``."""
    f = (height_px / 2) / math.tan(math.radians(fovy_deg) / 2)
    return Intrinsics(width_px, height_px, f, f, (width_px - 1) / 2, (height_px - 1) / 2)


def T_base_cam(m: mujoco.MjModel, d: mujoco.MjData, cam: str) -> np.ndarray:
    """(4, 4) pose of the OpenCV frame of camera ``cam`` in the base frame (needs mj_forward)."""
    i = m.camera(cam).id
    T = np.eye(4)
    T[:3, :3] = d.cam_xmat[i].reshape(3, 3) @ CV_FROM_MJ
    T[:3, 3] = d.cam_xpos[i]
    return T


def tag_pose_in_object(object_id: str) -> np.ndarray:
    """(4, 4) ``T_obj_tag`` of the tag on ``object_id`` (frames as in the module docstring)."""
    lw = load_labware()
    spec = lw.kinds[lw.kind_of(object_id)]
    face = spec.radius_m if spec.primitive == "cylinder" else spec.size_m[0] / 2
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = (face + 2 * TAG_PLATE_HALF_THICK_M, 0.0, spec.tag_z_m)
    return T


def body_pose(m: mujoco.MjModel, d: mujoco.MjData, body: str) -> np.ndarray:
    """(4, 4) world pose of a body (needs mj_forward)."""
    b = m.body(body).id
    T = np.eye(4)
    T[:3, :3] = d.xmat[b].reshape(3, 3)
    T[:3, 3] = d.xpos[b]
    return T


def tag_corners_world(m: mujoco.MjModel, d: mujoco.MjData, object_id: str) -> np.ndarray:
    """(4, 3) tag corners in the base frame, OpenCV order TL, TR, BR, BL."""
    lw = load_labware()
    s = lw.kinds[lw.kind_of(object_id)].tag_side_m / 2
    local = np.array([[-s, s, 0, 1], [s, s, 0, 1], [s, -s, 0, 1], [-s, -s, 0, 1]])
    T = body_pose(m, d, object_id) @ tag_pose_in_object(object_id)
    return (T @ local.T).T[:, :3]


def project(K: np.ndarray, T_base_c: np.ndarray, p_base: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates of (N, 3) base-frame points; z <= 0 gives NaN."""
    T_c_base = np.linalg.inv(T_base_c)
    pc = (T_c_base[:3, :3] @ p_base.T).T + T_c_base[:3, 3]
    uv = (K @ pc.T).T
    with np.errstate(divide="ignore", invalid="ignore"):
        out = uv[:, :2] / uv[:, 2:3]
    out[pc[:, 2] <= 0] = np.nan
    return out


@dataclass(frozen=True)
class TagView:
    """How camera ``cam`` sees the tag of ``object_id``: the geometric facts behind detectability."""

    object_id: str
    cam: str
    in_frame: bool
    unoccluded: bool
    edge_px: float
    off_normal_deg: float

    def facing(self, min_edge_px: float = 14.0, max_angle_deg: float = 72.0) -> bool:
        """In frame, large enough and turned toward the camera: necessary (not sufficient) for detection.

        Occlusion is left to the detector: the ray test counts the tinted glass of a vessel in front
        as an occluder, but the renderer shows the tag through it and the detector finds it.
        """
        return self.in_frame and self.edge_px >= min_edge_px and self.off_normal_deg <= max_angle_deg


def tag_view(m: mujoco.MjModel, d: mujoco.MjData, intr: Intrinsics, cam: str, object_id: str) -> TagView:
    """Project the tag's corners and cast rays from the camera to them (``mj_ray``)."""
    Tc = T_base_cam(m, d, cam)
    corners = tag_corners_world(m, d, object_id)
    uv = project(intr.K, Tc, corners)
    in_frame = bool(np.all(np.isfinite(uv))) and bool(
        np.all((uv[:, 0] >= 2) & (uv[:, 0] <= intr.width_px - 3) & (uv[:, 1] >= 2) & (uv[:, 1] <= intr.height_px - 3))
    )
    edge = float(np.min(np.linalg.norm(uv - np.roll(uv, 1, axis=0), axis=1))) if in_frame else 0.0
    origin = Tc[:3, 3]
    T_tag = body_pose(m, d, object_id) @ tag_pose_in_object(object_id)
    normal, centre = T_tag[:3, 2], T_tag[:3, 3]
    to_cam = origin - centre
    angle = math.degrees(math.acos(float(np.clip(normal @ to_cam / np.linalg.norm(to_cam), -1, 1))))
    tag_geom = m.geom(f"{object_id}_tag").id
    geomid = np.zeros(1, np.int32)
    clear = True
    # Shrink the corners slightly toward the centre so a ray grazing the plate's own edge counts as hitting it.
    for p in (*(centre + 0.85 * (c - centre) for c in corners), centre):
        vec = p - origin
        dist = mujoco.mj_ray(m, d, origin, vec / np.linalg.norm(vec), None, 1, -1, geomid)
        if dist < 0 or (int(geomid[0]) != tag_geom and dist < np.linalg.norm(vec) - 0.003):
            clear = False
            break
    return TagView(object_id, cam, in_frame, clear, edge, angle)


def detect_tags(rgb: np.ndarray) -> set[int]:
    """AprilTag 36h11 ids that ``cv2.aruco`` finds in an (H, W, 3) RGB frame (AprilTag corner refinement)."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
    _, ids, _ = det.detectMarkers(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    return set() if ids is None else {int(i) for i in ids.ravel()}


class CameraRig:
    """Offscreen renderer for the fixed cameras (shadows off; MSAA is off in the model)."""

    def __init__(self, m: mujoco.MjModel, cameras: tuple[str, ...], intr: Intrinsics) -> None:
        self.m, self.cameras, self.intr = m, cameras, intr
        self._renderer = mujoco.Renderer(m, height=intr.height_px, width=intr.width_px)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    def render(self, d: mujoco.MjData, cam: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB frame of ``cam``, row 0 at the top. Raises ValueError for an unknown camera."""
        if cam not in self.cameras:
            raise ValueError(f"unknown camera {cam!r}; cameras: {', '.join(self.cameras)}")
        self._renderer.update_scene(d, camera=cam)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()


def calibration(
    m: mujoco.MjModel, d: mujoco.MjData, cams: tuple[str, ...], intr: Intrinsics, rate_hz: float
) -> CalibrationFile:
    """The calibration of every camera (needs mj_forward); frames as in the module docstring."""
    doc = (
        "Camera calibration written by services/sim. K: OpenCV pinhole matrix (pixels, row 0 at the top), no "
        "distortion. T_base_cam: 4x4 pose of the OpenCV camera frame (x right, y down, z forward) in the arm base "
        "frame (x forward, y left, z up, origin at the arm base on the table top), metres."
    )
    out = [
        MatrixCameraCalibration(
            name=c,
            width_px=intr.width_px,
            height_px=intr.height_px,
            K=intr.K.tolist(),
            dist=[0.0] * 5,
            T_base_cam=np.round(T_base_cam(m, d, c), 12).tolist(),
            rate_hz=rate_hz,
        )
        for c in cams
    ]
    return CalibrationFile(doc=doc, cameras=out)


def write_calibration(path: pathlib.Path, calib: CalibrationFile) -> None:
    """Write ``calib`` as indented JSON to ``path``."""
    path.write_bytes(msgspec.json.format(msgspec.json.encode(calib), indent=2) + b"\n")
