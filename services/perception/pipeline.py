"""The perception core in one object: frames in, fused tags and World States out.

core = PerceptionCore(load_calibration("calib.json"))
core.observe({"cam1": rgb1, "cam2": rgb2}, stamp_ns)   # a frame pair
ws = core.ground(WorldStateRequest(targets=("beaker_A",)), stamp_ns)   # at a boundary
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from schemas.perception import WorldState, WorldStateRequest
from services.perception.calibration import Calibration
from services.perception.detect import DetectionStats, DetectorConfig, TagDetector, TagObservation
from services.perception.fusion import CameraModel, FusedTag, FusionConfig, FusionRejected, fuse_cameras
from services.perception.tags import TagRegistry
from services.perception.world_state import ObjectTracker, WorldStateConfig


@dataclass(frozen=True)
class PerceptionConfig:
    """All settings of the core; each part documents its own."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    world: WorldStateConfig = field(default_factory=WorldStateConfig)


class PerceptionCore:
    """Detector + fusion + tracker for a calibrated rig (pure: no bus, no clock of its own)."""

    def __init__(
        self,
        calibration: Calibration,
        config: PerceptionConfig | None = None,
        registry: TagRegistry | None = None,
    ) -> None:
        self.calibration = calibration
        self.config = config or PerceptionConfig()
        self.registry = registry or TagRegistry()
        self.detector = TagDetector(self.config.detector)
        self.tracker = ObjectTracker(self.registry, config=self.config.world)
        self.cameras = {
            name: CameraModel(c.T(), c.intrinsics.K(), c.intrinsics.D())
            for name, c in calibration.cameras.items()
        }
        self._sides = self.registry.sides_m()
        self.last_observations: dict[str, list[TagObservation]] = {}
        self.last_stats: dict[str, DetectionStats] = {}

    def observe(
        self, frames: Mapping[str, np.ndarray], stamp_ns: int, color: Literal["rgb", "bgr"] = "rgb"
    ) -> dict[int, FusedTag | FusionRejected]:
        """Detect in every camera's frame, fuse, and update the tracker.

        frames: {camera: (H, W) uint8 grey or (H, W, 3) uint8 in ``color`` order (the sim
        publishes rgb8)}. A camera missing from ``frames`` counts as seeing nothing.
        Raises ValueError for an uncalibrated camera or a frame of the wrong size."""
        obs: dict[str, list[TagObservation]] = {}
        for cam, img in frames.items():
            st = DetectionStats()
            obs[cam] = self.detector.detect(
                img, self.calibration.camera(cam).intrinsics, self._sides, cam, st, color
            )
            self.last_stats[cam] = st
        self.last_observations = obs
        fused = fuse_cameras(obs, self.cameras, self.config.fusion)
        self.tracker.update(fused, stamp_ns)
        return fused

    def ground(self, request: WorldStateRequest, stamp_ns: int) -> WorldState:
        """The World State at a boundary (see ``ObjectTracker.ground``)."""
        return self.tracker.ground(request, stamp_ns)
