"""Messages and routes of the viz service: the lab as Foxglove's own message types, beside the
project's types, so that Foxglove and Lichtblick show images, a 3D scene, logs and plots.

The Foxglove types mirror Foxglove's published JSON Schemas field for field; the schemas
themselves are vendored unchanged in ``schemas/foxglove_jsonschema/`` (MIT, from the npm package
``@foxglove/schemas`` 2.1.0) and are what the recorder writes into MCAP and what the tests
validate every message against. A Foxglove type's schema name is Foxglove's (``foxglove.SceneUpdate``),
so the Zenoh encoding is ``application/json;foxglove.SceneUpdate`` and the recorded channel carries
schema ``foxglove.SceneUpdate`` with encoding ``jsonschema``.

Frames: ``base`` is the arm base frame of every project pose (x toward the grid, y left, z up);
each arm link is ``fr5_link1``..``fr5_link6`` (MJCF body names), the flange ``flange``, the mounted
tool's centre point ``tcp``, and each labware object its own id (``beaker_A``).
"""

from __future__ import annotations

import functools
import json
import pathlib
from typing import Any, Literal

import msgspec

from schemas.base import Header, Message
from schemas.keys import Route

SCHEMA_DIR = pathlib.Path(__file__).resolve().parent / "foxglove_jsonschema"


class _F(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Base of the nested Foxglove structs (no version, no schema of their own)."""


class Time(_F, frozen=True, kw_only=True):
    """foxglove time: ``sec`` and ``nsec`` (0..999999999) since the Unix epoch."""

    sec: int
    nsec: int


class Duration(_F, frozen=True, kw_only=True):
    sec: int = 0
    nsec: int = 0


class Vector3(_F, frozen=True, kw_only=True):
    x: float
    y: float
    z: float


class Quaternion(_F, frozen=True, kw_only=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


class FPose(_F, frozen=True, kw_only=True):
    """foxglove.Pose (named apart from ``schemas.base.Pose``)."""

    position: Vector3
    orientation: Quaternion = Quaternion()


class Color(_F, frozen=True, kw_only=True):
    """RGBA, each 0..1."""

    r: float
    g: float
    b: float
    a: float = 1.0


class Point3(_F, frozen=True, kw_only=True):
    x: float
    y: float
    z: float


class KeyValuePair(_F, frozen=True, kw_only=True):
    key: str
    value: str


class FrameTransform(_F, frozen=True, kw_only=True):
    """The pose of ``child_frame_id`` in ``parent_frame_id`` (T_parent_child)."""

    timestamp: Time
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion


class CubePrimitive(_F, frozen=True, kw_only=True):
    """A box centred on ``pose``; ``size`` is its edge lengths (m)."""

    pose: FPose
    size: Vector3
    color: Color


class SpherePrimitive(_F, frozen=True, kw_only=True):
    """An ellipsoid centred on ``pose``; ``size`` is its diameters (m)."""

    pose: FPose
    size: Vector3
    color: Color


class CylinderPrimitive(_F, frozen=True, kw_only=True):
    """A cylinder along the pose's z, centred on ``pose``; ``size``: (diameter x, diameter y, height) m."""

    pose: FPose
    size: Vector3
    bottom_scale: float = 1.0
    top_scale: float = 1.0
    color: Color


class TextPrimitive(_F, frozen=True, kw_only=True):
    pose: FPose
    billboard: bool = True
    font_size: float = 14.0
    scale_invariant: bool = True
    color: Color
    text: str


LINE_STRIP = 0


class LinePrimitive(_F, frozen=True, kw_only=True):
    """``type`` 0: strip, 1: loop, 2: list. ``thickness`` in px when ``scale_invariant``."""

    type: int = LINE_STRIP
    pose: FPose
    thickness: float = 2.0
    scale_invariant: bool = True
    points: tuple[Point3, ...]
    color: Color
    colors: tuple[Color, ...] = ()
    indices: tuple[int, ...] = ()


class SceneEntity(_F, frozen=True, kw_only=True):
    """A visual element: its primitives are in ``frame_id``. ``frame_locked``: follow the frame
    as it moves (true for everything attached to a link or an object)."""

    timestamp: Time
    frame_id: str
    id: str
    lifetime: Duration = Duration()
    frame_locked: bool = True
    metadata: tuple[KeyValuePair, ...] = ()
    arrows: tuple[dict[str, Any], ...] = ()
    cubes: tuple[CubePrimitive, ...] = ()
    spheres: tuple[SpherePrimitive, ...] = ()
    cylinders: tuple[CylinderPrimitive, ...] = ()
    lines: tuple[LinePrimitive, ...] = ()
    triangles: tuple[dict[str, Any], ...] = ()
    texts: tuple[TextPrimitive, ...] = ()
    models: tuple[dict[str, Any], ...] = ()


DELETE_MATCHING_ID = 0
DELETE_ALL = 1


class SceneEntityDeletion(_F, frozen=True, kw_only=True):
    """``type`` 0: the entity ``id``; 1: every entity on the topic."""

    timestamp: Time
    type: int
    id: str = ""


class FoxgloveMessage(Message, frozen=True, kw_only=True):
    """Base of a top-level Foxglove message: its schema name is Foxglove's, its JSON Schema the
    vendored one (``foxglove_schema``)."""

    @classmethod
    def schema_name(cls) -> str:
        return f"foxglove.{cls.__name__}"


class FrameTransforms(FoxgloveMessage, frozen=True, kw_only=True):
    transforms: tuple[FrameTransform, ...]


class CompressedImage(FoxgloveMessage, frozen=True, kw_only=True):
    """``data``: the encoded image (base64 in JSON); ``format``: ``jpeg`` or ``png``."""

    timestamp: Time
    frame_id: str
    data: bytes
    format: Literal["jpeg", "png"]


class SceneUpdate(FoxgloveMessage, frozen=True, kw_only=True):
    """Deletions are applied before the entities; an entity replaces one of the same id."""

    deletions: tuple[SceneEntityDeletion, ...] = ()
    entities: tuple[SceneEntity, ...] = ()


LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR = 1, 2, 3, 4


class Log(FoxgloveMessage, frozen=True, kw_only=True):
    """``level``: 1 debug, 2 info, 3 warning, 4 error, 5 fatal; ``name``: the service."""

    timestamp: Time
    level: int
    message: str
    name: str
    file: str = ""
    line: int = 0


class ScalePlot(Message, frozen=True, kw_only=True):
    """The scale's displayed mass (g) for a Plot panel; ``header.stamp_ns`` is sim time."""

    header: Header
    timestamp: Time
    mass_g: float
    stable: bool


class HotplatePlot(Message, frozen=True, kw_only=True):
    """The hotplate's plate temperature (deg C) and stirrer speed (rpm) for a Plot panel; a setpoint
    that is off is None."""

    header: Header
    timestamp: Time
    temp_c: float
    setpoint_c: float | None
    rpm: float
    rpm_setpoint: float


@functools.cache
def foxglove_schema(tp: type[FoxgloveMessage]) -> dict[str, Any]:
    """The vendored JSON Schema of a Foxglove message type. Raises FileNotFoundError naming it."""
    path = SCHEMA_DIR / f"{tp.__name__}.json"
    if not path.is_file():
        raise FileNotFoundError(f"no vendored Foxglove schema for {tp.schema_name()} at {path}")
    schema: dict[str, Any] = json.loads(path.read_text())
    return schema


TF = Route("viz", "state", "tf", FrameTransforms,
           doc="arm links, flange, tool centre point and every labware object, >= 10 Hz")
ROBOT = Route("viz", "state", "robot", SceneUpdate, doc="the FR5 model as primitives per link and the mounted tool, 1 Hz")
SCENE = Route("viz", "state", "scene", SceneUpdate,
              doc="the World State: labware with labels, the 12 cells, stirrer and scale; on change and 1 Hz")
PLAN = Route("viz", "state", "plan", SceneUpdate,
             doc="the executing trajectory's flange path and swept spheres; cleared when the goal ends")
CAM1 = Route("viz", "state", "cam1", CompressedImage, lossy=True, doc="camera 1 as a JPEG")
CAM2 = Route("viz", "state", "cam2", CompressedImage, lossy=True, doc="camera 2 as a JPEG")
CAMERAS: dict[str, Route] = {"cam1": CAM1, "cam2": CAM2}
LOG = Route("viz", "event", "log", Log, doc="every service's errors, the executive's and the skills' progress")
SCALE = Route("viz", "state", "scale", ScalePlot, doc="scale mass for plotting")
HOTPLATE = Route("viz", "state", "hotplate", HotplatePlot, doc="hotplate temperature and rpm for plotting")

ROUTES: tuple[Route, ...] = (TF, ROBOT, SCENE, PLAN, CAM1, CAM2, LOG, SCALE, HOTPLATE)
