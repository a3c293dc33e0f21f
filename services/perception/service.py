"""The perception service shell: camera frames and raw sensors in, World States and filtered streams out.

    python -m services.perception

- Subscribes ``sim/state/cam1|cam2`` (binary: rgb8 payload, ``FrameHeader`` attachment) and keeps
  the latest frame of each camera; decoding runs on the bus's worker threads.
- Serves ``perception/rpc/world_state``: notes the frames it has, asks ``sim/rpc/capture`` to
  render now (when the table has that route and a sim answers it), waits up to
  ``frame_wait_s`` for a frame from every calibrated camera that arrived after the request,
  detects, fuses and grounds (``PerceptionCore``), publishes the World State on
  ``perception/event/world_state`` and replies with it. A camera whose frame did not arrive in
  time gives an ``unavailable`` Error ("timed out: no new frame from cam2 ...") naming it, never a
  World State from older frames.
- Subscribes ``sim/state/scale`` and ``sim/state/hotplate`` and publishes ``perception/state/scale``
  and ``perception/state/temperature`` at the filters' fixed rates on sim time
  (``streams.SensorStreams``), each stamped with the sim time of its raw sample and carrying
  the filter's group delay.

Environment (``PerceptionServiceConfig.from_env``; plus the bus variables of
``services.runtime.config``):

    AUTOCHEM_PERCEPTION_CALIBRATION  calibration file (default: models/camera_calibration.json)
    AUTOCHEM_PERCEPTION_INFLATE_M    margin added to non-target objects, m (default 0.01)
    AUTOCHEM_PERCEPTION_FUSION       reprojection (default), triangulate or eq2
    AUTOCHEM_PERCEPTION_FRAME_WAIT_S how long a world_state request waits for new frames, s (default 3)
    AUTOCHEM_PERCEPTION_CAPTURE      1 (default): ask sim/rpc/capture first; 0: only wait for frames
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from schemas.base import Error
from schemas.keys import Route
from schemas.perception import (
    SCALE,
    TEMPERATURE,
    WORLD_STATE,
    WORLD_STATE_EVENT,
    WorldState,
    WorldStateRequest,
)
from schemas.sim import FrameHeader, HotplateRaw, ScaleRaw
from schemas.table import TABLE, route_for
from services.perception.calibration import Calibration, load_calibration
from services.perception.fusion import FUSION_METHODS, FusionConfig
from services.perception.pipeline import PerceptionConfig, PerceptionCore
from services.perception.streams import SensorStreams
from services.perception.world_state import SERVICE, WorldStateConfig
from services.runtime import ConfigError, RpcError, ServiceContext, ServiceError
from services.runtime.bus import Bus

ROOT = pathlib.Path(__file__).resolve().parents[2]
DEFAULT_CALIBRATION = ROOT / "models" / "camera_calibration.json"
ENVIRONMENT: tuple[tuple[str, str], ...] = (
    ("AUTOCHEM_PERCEPTION_CALIBRATION", "calibration file (default models/camera_calibration.json)"),
    ("AUTOCHEM_PERCEPTION_INFLATE_M", "margin added to non-target objects, m (default 0.01)"),
    ("AUTOCHEM_PERCEPTION_FUSION", "reprojection (default), triangulate or eq2"),
    ("AUTOCHEM_PERCEPTION_FRAME_WAIT_S", "how long a world_state request waits for new frames, s (default 3)"),
    ("AUTOCHEM_PERCEPTION_CAPTURE", "1 (default): ask sim/rpc/capture first; 0: only wait for frames"),
)
"""The variables of the module docstring, for ``python -m services.perception --help``."""
log = logging.getLogger("autochem.perception")


@dataclass(frozen=True)
class PerceptionServiceConfig:
    """calibration_path: the rig's calibration file (by default the one the sim writes);
    inflate_m: non-target margin, m (``WorldStateConfig``'s 10 mm, which documents why); fusion: a
    ``FUSION_METHODS`` name (``FusionConfig``'s default); frame_wait_s: the bound a request waits
    for new frames, s (the sim's periodic frames come every 0.2 s at its default 5 Hz); capture: ask
    the sim to render at once instead of waiting for its periodic frames (on by default: a request
    then waits for one render, not for the next period)."""

    calibration_path: pathlib.Path = DEFAULT_CALIBRATION
    inflate_m: float = WorldStateConfig().inflate_m
    fusion: str = FusionConfig().method
    frame_wait_s: float = 3.0
    capture: bool = True

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> PerceptionServiceConfig:
        """Parse the ``AUTOCHEM_PERCEPTION_*`` variables. Raises ConfigError naming a bad one."""

        def num(name: str, default: float, lo: float, hi: float) -> float:
            text = env.get(name)
            if text is None:
                return default
            try:
                v = float(text)
            except ValueError:
                raise ConfigError(f"{name}={text!r} is not a number") from None
            if not lo <= v <= hi:
                raise ConfigError(f"{name}={text!r} must be in [{lo:g}, {hi:g}]")
            return v

        path = pathlib.Path(env.get("AUTOCHEM_PERCEPTION_CALIBRATION", str(DEFAULT_CALIBRATION)))
        if not path.is_file():
            raise ConfigError(f"AUTOCHEM_PERCEPTION_CALIBRATION={str(path)!r}: no such file")
        fusion = env.get("AUTOCHEM_PERCEPTION_FUSION", cls.fusion)
        if fusion not in FUSION_METHODS:
            raise ConfigError(
                f"AUTOCHEM_PERCEPTION_FUSION={fusion!r} is not a fusion method; valid: {', '.join(FUSION_METHODS)}"
            )
        capture = env.get("AUTOCHEM_PERCEPTION_CAPTURE", "1")
        if capture not in ("0", "1"):
            raise ConfigError(f"AUTOCHEM_PERCEPTION_CAPTURE={capture!r} must be 0 or 1")
        return cls(
            calibration_path=path,
            inflate_m=num("AUTOCHEM_PERCEPTION_INFLATE_M", cls.inflate_m, 0.0, 0.1),
            fusion=fusion,
            frame_wait_s=num("AUTOCHEM_PERCEPTION_FRAME_WAIT_S", cls.frame_wait_s, 0.01, 60.0),
            capture=capture == "1",
        )

    def load_calibration(self) -> Calibration:
        """The calibration file. Raises ConfigError naming the variable when it does not parse."""
        try:
            return load_calibration(self.calibration_path)
        except (ValueError, OSError) as exc:
            raise ConfigError(f"AUTOCHEM_PERCEPTION_CALIBRATION={str(self.calibration_path)!r}: {exc}") from None

    def core_config(self) -> PerceptionConfig:
        return PerceptionConfig(
            fusion=FusionConfig(method=self.fusion),  # type: ignore[arg-type]  # checked in from_env
            world=WorldStateConfig(inflate_m=self.inflate_m),
        )


def frame_route(camera: str) -> Route:
    """The sim's route of one camera, binary (raw pixels + ``FrameHeader``) as the contract says,
    whether or not the table marks it so yet."""
    r = route_for(f"sim/state/{camera}")
    return r if r.binary else dataclasses.replace(r, binary=True, lossy=True)


@dataclass(frozen=True)
class Frame:
    """One decoded frame: rgb (H, W, 3) uint8, its sim time and its arrival number."""

    rgb: np.ndarray
    stamp_ns: int
    seq: int


class FrameStore:
    """The latest frame per camera, and a wait for frames that arrive after a given moment."""

    def __init__(self, cameras: tuple[str, ...]) -> None:
        self.cameras = cameras
        self._latest: dict[str, Frame] = {}
        self._seq = 0
        self._cv = threading.Condition()

    def put(self, camera: str, rgb: np.ndarray, stamp_ns: int) -> None:
        with self._cv:
            self._seq += 1
            self._latest[camera] = Frame(rgb, stamp_ns, self._seq)
            self._cv.notify_all()

    def mark(self) -> int:
        """The arrival number now: frames with a larger one arrived after this call."""
        with self._cv:
            return self._seq

    def wait_newer(self, mark: int, timeout_s: float) -> tuple[dict[str, Frame], list[str]]:
        """Wait up to ``timeout_s`` for a frame newer than ``mark`` from every camera.
        Returns (the newer frames, the cameras still missing)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                fresh = {c: f for c, f in self._latest.items() if f.seq > mark and c in self.cameras}
                missing = [c for c in self.cameras if c not in fresh]
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    return fresh, missing
                self._cv.wait(left)


def decode_frame(camera: str, header: FrameHeader, data: bytes, expected: tuple[int, int]) -> np.ndarray:
    """The (H, W, 3) uint8 image of one frame message. Raises ValueError naming what is wrong."""
    cam, w, h, enc = header.camera, header.width_px, header.height_px, header.encoding
    if cam != camera:
        raise ValueError(f"frame on the {camera} route says camera {cam!r}")
    if enc != "rgb8":
        raise ValueError(f"{camera}: encoding {enc!r} is not rgb8")
    if (w, h) != expected:
        raise ValueError(f"{camera}: frame is {w}x{h} px, calibration says {expected[0]}x{expected[1]}")
    if len(data) != w * h * 3:
        raise ValueError(f"{camera}: {len(data)} bytes, expected {w}x{h}x3 = {w * h * 3}")
    return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)


class PerceptionService:
    """The wiring: one core, one frame store, two sensor streams, on one bus."""

    def __init__(self, bus: Bus, config: PerceptionServiceConfig) -> None:
        self.bus = bus
        self.config = config
        self.calibration = config.load_calibration()
        self.core = PerceptionCore(self.calibration, config.core_config())
        self._core_lock = threading.Lock()
        self.cameras = tuple(sorted(self.calibration.cameras))
        self.frames = FrameStore(self.cameras)
        self.capture_route = TABLE.get("sim/rpc/capture") if config.capture else None
        self.streams = SensorStreams()

    def declare(self) -> None:
        for cam in self.cameras:
            intr = self.calibration.camera(cam).intrinsics
            self.bus.subscribe(frame_route(cam), self._on_frame(cam, (intr.width_px, intr.height_px)))
        self.bus.subscribe(route_for("sim/state/scale"), self._on_scale)
        self.bus.subscribe(route_for("sim/state/hotplate"), self._on_hotplate)
        self._ws_pub = self.bus.publisher(WORLD_STATE_EVENT)
        self._scale_pub = self.bus.publisher(SCALE)
        self._temp_pub = self.bus.publisher(TEMPERATURE)
        self.bus.serve(WORLD_STATE, self.world_state)

    def _on_frame(self, camera: str, size: tuple[int, int]) -> Callable[[tuple[FrameHeader, bytes]], None]:
        def handle(item: tuple[FrameHeader, bytes]) -> None:
            header, data = item
            try:
                rgb = decode_frame(camera, header, data, size)
            except ValueError as exc:
                self.bus.report_error(Error(code="validation", field=camera, message=str(exc), service=SERVICE))
                return
            self.frames.put(camera, rgb, header.header.stamp_ns)

        return handle

    def _on_scale(self, msg: ScaleRaw) -> None:
        for r in self.streams.on_scale(msg):
            self._scale_pub.put(r)

    def _on_hotplate(self, msg: HotplateRaw) -> None:
        for r in self.streams.on_hotplate(msg):
            self._temp_pub.put(r)

    def _capture(self) -> None:
        """Ask the sim to render now; a sim without the rpc (or none at all) leaves the periodic frames."""
        if self.capture_route is None:
            return
        try:
            self.bus.call(self.capture_route, self.capture_route.type(), timeout_s=self.config.frame_wait_s)
        except RpcError as exc:
            # the periodic frames are the fallback, and the wait that follows bounds it
            log.debug("sim/rpc/capture: %s; waiting for periodic frames", exc)

    def world_state(self, request: WorldStateRequest) -> WorldState:
        """The rpc: ground a World State from frames newer than this request (module docstring)."""
        mark = self.frames.mark()
        t0 = time.monotonic()
        self._capture()
        left = max(self.config.frame_wait_s - (time.monotonic() - t0), 0.0)
        fresh, missing = self.frames.wait_newer(mark, left)
        if missing:
            raise ServiceError(
                Error(
                    # not "timeout": Bus.call replaces a timeout Error's message with its own
                    # "did not answer", which would hide the camera's name from the caller
                    code="unavailable",
                    field="cameras",
                    service=SERVICE,
                    request_id=request.header.request_id,
                    message=f"timed out: no new frame from {', '.join(missing)} within "
                    f"{self.config.frame_wait_s:g} s of the world_state request "
                    f"(got: {', '.join(sorted(fresh)) or 'none'})",
                )
            )
        stamp = max(f.stamp_ns for f in fresh.values())
        with self._core_lock:
            self.core.observe({c: f.rgb for c, f in fresh.items()}, stamp, color="rgb")
            ws = self.core.ground(request, stamp)
        self._ws_pub.put(ws, request_id=request.header.request_id)
        return ws


def setup(ctx: ServiceContext) -> None:
    """``run_service`` hook: parse the config, declare everything. Raises ConfigError."""
    svc = PerceptionService(ctx.bus, PerceptionServiceConfig.from_env(ctx.env))
    svc.declare()
    ctx.log.info(
        "cameras %s, calibration %s, fusion %s, inflate %.3f m, capture %s",
        ",".join(svc.cameras), svc.config.calibration_path, svc.config.fusion, svc.config.inflate_m,
        "on" if svc.capture_route is not None else "off",
    )
