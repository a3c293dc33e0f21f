"""The tag registry: which tag id belongs to which object, its size, and where it is mounted.

Mounting (``models/labware.json``'s ``_doc``): the tag sits on a flat plate on the object's
side facing the object's local +x, at height ``tag_z_m`` above the object's centre, its printed
face's outward normal along +x. The tag stands upright, so in the object frame

    tag x (marker right) = object +y,  tag y (marker up) = object +z,  tag z (normal) = object +x,

and the tag centre is at (half_width + standoff_m, 0, tag_z_m), where half_width is the
cylinder's radius or half the box's x size, and ``standoff_m`` is the distance along +x from the
primitive's surface to the printed face (the plate's thickness). That one number is the only
mounting parameter not in the registry; the sim must use the same value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models import Labware, LabwareKind, load_labware
from services.perception.geometry import F64, inv_T, make_T

DEFAULT_STANDOFF_M = 0.002
"""Default plate thickness between the primitive's surface and the tag face (m)."""

R_OBJ_TAG: F64 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Columns: tag x, y, z axes in the object frame (object +y, +z, +x)."""


def half_width_x_m(kind: LabwareKind) -> float:
    """Distance from the object's centre to its surface along local +x (m)."""
    return kind.radius_m if kind.primitive == "cylinder" else kind.size_m[0] / 2.0


def T_obj_tag(kind: LabwareKind, standoff_m: float = DEFAULT_STANDOFF_M) -> F64:
    """(4, 4) pose of the tag frame in the object frame for a labware kind."""
    if standoff_m < 0:
        raise ValueError(f"standoff_m must be >= 0, got {standoff_m}")
    return make_T(R_OBJ_TAG, (half_width_x_m(kind) + standoff_m, 0.0, kind.tag_z_m))


def T_tag_obj(kind: LabwareKind, standoff_m: float = DEFAULT_STANDOFF_M) -> F64:
    """(4, 4) the paper's fixed offset tT_o (eq. 3): the object centre in the tag frame."""
    return inv_T(T_obj_tag(kind, standoff_m))


@dataclass(frozen=True)
class TagInfo:
    """One registered tag: its id, the object that carries it, the object's kind and the side (m)."""

    tag_id: int
    object_id: str
    kind: str
    side_m: float


class TagRegistry:
    """Lookup of tags by id and by object, built from the labware registry."""

    def __init__(self, labware: Labware | None = None, standoff_m: float = DEFAULT_STANDOFF_M) -> None:
        self.labware = labware or load_labware()
        self.standoff_m = standoff_m
        self.by_id: dict[int, TagInfo] = {}
        self.by_object: dict[str, TagInfo] = {}
        for obj, tag_id in self.labware.instances.items():
            kind = self.labware.kind_of(obj)
            if kind not in self.labware.kinds:
                raise ValueError(f"object {obj!r}: kind {kind!r} is not in the labware kinds")
            if tag_id in self.by_id:
                raise ValueError(
                    f"tag id {tag_id} is registered twice ({self.by_id[tag_id].object_id}, {obj})"
                )
            info = TagInfo(
                tag_id=tag_id, object_id=obj, kind=kind, side_m=self.labware.kinds[kind].tag_side_m
            )
            self.by_id[tag_id] = info
            self.by_object[obj] = info

    def sides_m(self) -> dict[int, float]:
        """{tag id: black-square side in m}, the detector's input."""
        return {i: t.side_m for i, t in self.by_id.items()}

    def kind(self, object_id: str) -> LabwareKind:
        """The labware kind of an object. Raises ValueError naming an unknown object."""
        if object_id not in self.by_object:
            raise ValueError(f"unknown object {object_id!r}; known: {', '.join(sorted(self.by_object))}")
        return self.labware.kinds[self.by_object[object_id].kind]

    def T_tag_obj(self, object_id: str) -> F64:
        """(4, 4) tag-to-object offset of one object."""
        return T_tag_obj(self.kind(object_id), self.standoff_m)

    def T_obj_tag(self, object_id: str) -> F64:
        """(4, 4) object-to-tag transform of one object."""
        return T_obj_tag(self.kind(object_id), self.standoff_m)
