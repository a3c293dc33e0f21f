"""Messages and routes of the perception service. See schemas/keys.py for the key layout.

The World State is the canonical description of the lab that perception publishes at
procedure boundaries (paper, Section III-C2): every localized labware object with its primitive
in the arm base frame, the fixed equipment, the mounted tool and the 12-cell grid occupancy.
An object that should be there but that no camera validated at the boundary appears in
``errors`` (one ``Error`` naming it) and is absent from ``objects``: never a stale pose.

Frames: every ``Pose`` is ``T_base_<thing>`` in the arm base frame (x forward, y left, z up, m).
An object's frame is at its primitive's geometric centre, z along the cylinder axis / box
height (``models/labware.json``).
"""

from __future__ import annotations

from typing import Literal

import msgspec

from schemas.base import Error, Header, Message, Pose
from schemas.keys import Route

PrimitiveKind = Literal["cylinder", "box"]
PoseSource = Literal["fused", "single", "tracked"]


class Primitive(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Collision primitive in the object's own frame, centred on its origin.

    cylinder: ``radius_m`` and ``height_m`` (axis along local z); box: ``size_m`` (x, y, z edge
    lengths). The unused fields stay 0.
    """

    kind: PrimitiveKind
    radius_m: float = 0.0
    height_m: float = 0.0
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


class ObjectState(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One localized labware object.

    id: registry id (``beaker_A``); kind: labware kind (``beaker``); pose: T_base_obj;
    primitive: true dimensions; inflate_m: collision margin to add on every side (0 for a
    target of the current procedure, the configured margin for a non-target obstacle);
    is_target: named as a target in the request; cell: ``G1``..``G12`` holding the object's
    centre, or None off the grid; source: ``fused`` (two views), ``single`` (one view) or
    ``tracked`` (last validated pose, only outside a boundary);
    cameras: the cameras whose views produced the pose; seen_ns: sim time of that validation.
    """

    id: str
    kind: str
    pose: Pose
    primitive: Primitive
    inflate_m: float
    is_target: bool
    cell: str | None
    source: PoseSource
    cameras: tuple[str, ...]
    seen_ns: int


class EquipmentState(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A fixed obstacle from ``models/lab_layout.json`` (scale, hotplate-stirrer): never moves."""

    id: str
    kind: str
    cell: str
    pose: Pose
    primitive: Primitive


class WorldState(Message, frozen=True, kw_only=True):
    """The lab at one procedure boundary.

    grid: every cell ``G1``..``G12`` -> the id of the object whose centre lies in it (the one
        nearest the cell centre if several do), or None. Equipment is listed in ``equipment``
        with its cell, not in ``grid``.
    mounted_tool: the end-effector on the flange (an input of the request), None for bare.
    errors: one ``Error`` per object that could not be localized (code ``unavailable``,
        ``object_id`` set); a consumer must not plan while it is non-empty.
    """

    header: Header = Header()
    objects: tuple[ObjectState, ...]
    equipment: tuple[EquipmentState, ...]
    mounted_tool: str | None
    grid: dict[str, str | None]
    errors: tuple[Error, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.errors


class WorldStateRequest(Message, frozen=True, kw_only=True):
    """Request of ``perception/rpc/world_state``: ground the World State now.

    targets: objects manipulated by the coming procedure (not inflated);
    required: objects that must be localized even if perception has never seen them (e.g.
        every object the protocol names); every object seen before is required as well;
    mounted_tool: the end-effector on the flange, as the skills service reports it.
    """

    header: Header = Header()
    targets: tuple[str, ...] = ()
    required: tuple[str, ...] = ()
    mounted_tool: str | None = None


class ScaleReading(Message, frozen=True, kw_only=True):
    """Filtered scale stream. mass_g: filtered; raw_g: the latest raw sample; settled: the
    filtered value has stayed within the settle band for the settle time; delay_s: the
    filter's group delay at the configured rate (a consumer predicts ``delay_s`` ahead)."""

    header: Header = Header()
    mass_g: float
    raw_g: float
    settled: bool
    delay_s: float


class TemperatureReading(Message, frozen=True, kw_only=True):
    """Filtered hotplate temperature stream (deg C), with the filter's group delay."""

    header: Header = Header()
    temp_c: float
    raw_c: float
    delay_s: float


WORLD_STATE = Route(
    "perception", "rpc", "world_state", WorldStateRequest, WorldState, doc="ground the World State now"
)
WORLD_STATE_EVENT = Route(
    "perception", "event", "world_state", WorldState, doc="every World State grounded, as replied"
)
SCALE = Route("perception", "state", "scale", ScaleReading, doc="filtered scale weight at the sensor rate")
TEMPERATURE = Route(
    "perception", "state", "temperature", TemperatureReading, doc="filtered hotplate temperature"
)

ROUTES: tuple[Route, ...] = (WORLD_STATE, WORLD_STATE_EVENT, SCALE, TEMPERATURE)
