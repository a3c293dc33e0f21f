"""The camera calibration file: intrinsics and extrinsics of every fixed camera.

The sim writes it (``services/sim``) and perception reads it; on a real rig a calibration
routine would write the same file. JSON, one object, decoded with ``msgspec`` into
``Calibration``. Example (one camera shown)::

    {
      "version": 1,
      "cameras": {
        "cam1": {
          "intrinsics": {"fx": 461.0, "fy": 461.0, "cx": 319.5, "cy": 239.5,
                         "width_px": 640, "height_px": 480, "dist_coeffs": []},
          "T_base_cam": {"position_m": [1.05, 0.55, 0.75],
                         "quat_wxyz": [0.2, 0.3, 0.8, -0.4], "frame": "base"}
        }
      }
    }

- ``fx, fy, cx, cy`` are in pixels, OpenCV's pinhole model (pixel (0, 0) is the centre of the
  top-left pixel). ``dist_coeffs`` are OpenCV's (k1, k2, p1, p2[, k3...]); empty for an ideal
  pinhole such as a MuJoCo camera.
- ``T_base_cam`` is the camera pose in the arm base frame with **OpenCV camera axes**
  (x right, y down, z forward along the optical axis). A MuJoCo camera looks down its -z with
  +y up; ``from_mujoco_camera`` does that conversion.
"""

from __future__ import annotations

import math
import pathlib

import msgspec
import numpy as np

from schemas.base import Pose
from schemas.calibration import CalibrationFile
from services.perception.geometry import F64, R_to_quat, look_at_R_cv, pose_to_T


class CameraIntrinsics(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Pinhole intrinsics in pixels (OpenCV convention) and the image size."""

    fx: float
    fy: float
    cx: float
    cy: float
    width_px: int
    height_px: int
    dist_coeffs: tuple[float, ...] = ()

    def K(self) -> F64:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def D(self) -> F64:
        """(N,) distortion coefficients for OpenCV (N = 0 for an ideal pinhole)."""
        return np.asarray(self.dist_coeffs, dtype=np.float64)


class CameraCalibration(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One fixed camera: intrinsics and ``T_base_cam`` (OpenCV camera axes)."""

    intrinsics: CameraIntrinsics
    T_base_cam: Pose

    def T(self) -> F64:
        """(4, 4) T_base_cam."""
        return pose_to_T(self.T_base_cam)


class Calibration(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Every camera of the rig, keyed by camera name (``cam1``, ``cam2``)."""

    cameras: dict[str, CameraCalibration]
    version: int = 1

    def camera(self, name: str) -> CameraCalibration:
        """The calibration of one camera. Raises ValueError listing the known cameras."""
        if name not in self.cameras:
            raise ValueError(f"no calibration for camera {name!r}; known: {', '.join(sorted(self.cameras))}")
        return self.cameras[name]


def from_matrix_file(f: CalibrationFile) -> Calibration:
    """The sim's matrix-form calibration file (``schemas.calibration``) as a ``Calibration``. Raises
    ValueError for a non-pinhole K or a T_base_cam that is not a rigid transform."""
    cams: dict[str, CameraCalibration] = {}
    for c in f.cameras:
        K = np.asarray(c.K, dtype=np.float64)
        T = np.asarray(c.T_base_cam, dtype=np.float64)
        if K.shape != (3, 3) or abs(K[0, 1]) > 1e-9 or not np.allclose(K[2], (0, 0, 1)):
            raise ValueError(f"camera {c.name!r}: K must be a 3x3 pinhole matrix without skew")
        R = T[:3, :3]
        if T.shape != (4, 4) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError(f"camera {c.name!r}: T_base_cam is not a rigid 4x4 transform")
        intr = CameraIntrinsics(
            fx=float(K[0, 0]),
            fy=float(K[1, 1]),
            cx=float(K[0, 2]),
            cy=float(K[1, 2]),
            width_px=c.width_px,
            height_px=c.height_px,
            dist_coeffs=() if not any(c.dist) else tuple(float(x) for x in c.dist),
        )
        cams[c.name] = CameraCalibration(intrinsics=intr, T_base_cam=_pose(R, T[:3, 3]))
    return Calibration(cameras=cams)


def load_calibration(path: str | pathlib.Path) -> Calibration:
    """Read and validate a calibration file, in this module's form or the sim's matrix form
    (``schemas.calibration.CalibrationFile``). Raises msgspec.ValidationError naming the bad field."""
    raw = pathlib.Path(path).read_bytes()
    if b'"doc"' in raw and b'"K"' in raw:
        return from_matrix_file(msgspec.json.decode(raw, type=CalibrationFile))
    return msgspec.json.decode(raw, type=Calibration)


def save_calibration(calib: Calibration, path: str | pathlib.Path) -> None:
    """Write a calibration file (pretty-printed JSON)."""
    pathlib.Path(path).write_bytes(msgspec.json.format(msgspec.json.encode(calib), indent=2))


def intrinsics_from_fovy(fovy_deg: float, width_px: int, height_px: int) -> CameraIntrinsics:
    """Square-pixel pinhole intrinsics for a vertical field of view (MuJoCo's camera model):
    fy = (H/2) / tan(fovy/2), fx = fy, principal point at the image centre ((W-1)/2, (H-1)/2)."""
    f = (height_px / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    return CameraIntrinsics(
        fx=f, fy=f, cx=(width_px - 1) / 2.0, cy=(height_px - 1) / 2.0, width_px=width_px, height_px=height_px
    )


def _pose(R: F64, t: F64 | tuple[float, ...]) -> Pose:
    q = R_to_quat(R)
    return Pose(
        position_m=(float(t[0]), float(t[1]), float(t[2])),
        quat_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        frame="base",
    )


def from_mujoco_camera(
    fovy_deg: float, width_px: int, height_px: int, cam_xpos: F64, cam_xmat: F64
) -> CameraCalibration:
    """Calibration of a MuJoCo camera from ``data.cam_xpos[i]`` (3,) m and ``data.cam_xmat[i]``
    (9,) or (3, 3), both in the world frame, which must coincide with the arm base frame.

    MuJoCo's camera looks down its -z with +y up, so R_base_cam(cv) = R_mj @ diag(1, -1, -1).
    """
    R_mj = np.asarray(cam_xmat, dtype=np.float64).reshape(3, 3)
    R_cv = R_mj @ np.diag([1.0, -1.0, -1.0])
    return CameraCalibration(
        intrinsics=intrinsics_from_fovy(fovy_deg, width_px, height_px),
        T_base_cam=_pose(R_cv, np.asarray(cam_xpos, dtype=np.float64)),
    )


def nominal_calibration(
    mounts: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]],
    fovy_deg: float,
    width_px: int,
    height_px: int,
) -> Calibration:
    """A calibration from nominal mounts ``{name: (position_m, look_at_m)}``, as listed in
    ``models/lab_layout.json``'s ``cameras``. Used for synthetic scenes and as a sanity
    reference for the sim's file; a real rig is calibrated, not assumed."""
    K = intrinsics_from_fovy(fovy_deg, width_px, height_px)
    cams = {
        name: CameraCalibration(intrinsics=K, T_base_cam=_pose(look_at_R_cv(pos, tgt), pos))
        for name, (pos, tgt) in mounts.items()
    }
    return Calibration(cameras=cams)


def layout_calibration() -> Calibration:
    """``nominal_calibration`` of the two cameras in ``models/lab_layout.json``."""
    from models import load_layout

    cams = load_layout().cameras
    mounts: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {}
    for name, spec in cams.items():
        if isinstance(spec, dict) and "position_m" in spec:
            p, t = spec["position_m"], spec["look_at_m"]
            mounts[name] = ((float(p[0]), float(p[1]), float(p[2])), (float(t[0]), float(t[1]), float(t[2])))
    fovy = cams["fovy_deg"]
    w, h = cams["width_px"], cams["height_px"]
    if not (isinstance(fovy, (int, float)) and isinstance(w, int) and isinstance(h, int)):
        raise ValueError("lab_layout.json cameras: fovy_deg, width_px and height_px must be numbers")
    return nominal_calibration(mounts, float(fovy), w, h)


__all__ = [
    "CameraIntrinsics",
    "from_matrix_file",
    "CameraCalibration",
    "Calibration",
    "load_calibration",
    "save_calibration",
    "intrinsics_from_fovy",
    "from_mujoco_camera",
    "nominal_calibration",
    "layout_calibration",
]
