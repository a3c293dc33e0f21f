"""The viz service shell: the lab's own messages in, Foxglove messages out on ``viz/*`` (``schemas/viz.py``).

    python -m services.viz

Environment (parsed once by ``VizConfig.from_env``; a bad value exits 2 naming the variable):

    AUTOCHEM_VIZ_TF_HZ         frame transforms per second of wall time, 10..50 (default 20), each
                               the full tree from the latest joints (which arrive at 50 Hz of sim time)
    AUTOCHEM_VIZ_IMAGE_FORMAT  ``jpeg`` (default) or ``png`` for the camera images
    AUTOCHEM_VIZ_JPEG_QUALITY  1..100 (default 85)

The robot model and the scene are republished every second as well as on change, so a viewer that
connects late, or a recording that starts late, still holds them.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from models import load_layout, load_tools
from schemas import executive, perception, sim, skills, viz
from schemas.base import Error, Message
from schemas.keys import Route, error_route
from schemas.perception import WorldState
from schemas.sim import FrameHeader, JointStates, ToolState
from services.runtime import ServiceContext, run_service
from services.runtime.bus import BusClosed
from services.runtime.config import ConfigError
from services.viz import adapters
from services.viz.frames import LabFrames
from services.viz.robot import arm_model

IMAGE_FORMATS = ("jpeg", "png")
M = TypeVar("M", bound=Message)


@dataclass(frozen=True)
class VizConfig:
    tf_hz: float = 20.0
    image_format: str = "jpeg"
    jpeg_quality: int = 85

    def __post_init__(self) -> None:
        if not 10.0 <= self.tf_hz <= 50.0:
            raise ConfigError(f"AUTOCHEM_VIZ_TF_HZ must be in [10, 50], got {self.tf_hz:g}")
        if self.image_format not in IMAGE_FORMATS:
            raise ConfigError(f"AUTOCHEM_VIZ_IMAGE_FORMAT must be one of {', '.join(IMAGE_FORMATS)}, "
                              f"got {self.image_format!r}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"AUTOCHEM_VIZ_JPEG_QUALITY must be in [1, 100], got {self.jpeg_quality}")

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> VizConfig:
        """Parse the variables of the module docstring. Raises ConfigError naming the variable."""
        def num(name: str, default: str, conv: Callable[[str], Any]) -> Any:
            raw = env.get(name, "").strip() or default
            try:
                return conv(raw)
            except ValueError:
                raise ConfigError(f"{name}={raw!r} is not a number") from None
        return cls(tf_hz=num("AUTOCHEM_VIZ_TF_HZ", "20", float),
                   image_format=env.get("AUTOCHEM_VIZ_IMAGE_FORMAT", "").strip() or "jpeg",
                   jpeg_quality=num("AUTOCHEM_VIZ_JPEG_QUALITY", "85", int))


class Viz:
    """The state the adapters need between messages: the frame tree, the World State, the running plan.
    Handlers run on the bus's worker threads (one per subscription), so the state is behind a lock."""

    def __init__(self, ctx: ServiceContext, cfg: VizConfig) -> None:
        self.ctx, self.cfg = ctx, cfg
        self.arm = arm_model()
        self.layout = load_layout()
        self.tools = load_tools()
        self.frames = LabFrames()
        self.world: WorldState | None = None
        self.plan_goal: str | None = None
        self._lock = threading.Lock()
        self._q_rad: tuple[float, ...] | None = None
        self._stop_tf = threading.Event()
        self._tf_thread = threading.Thread(target=self.tf_loop, name="viz-tf", daemon=True)
        self._mounted: str | None = None
        bus = ctx.bus
        self._pub = {r.rel: bus.publisher(r) for r in viz.ROUTES}

    def put(self, route: Route, msg: Message) -> None:
        try:
            self._pub[route.rel].put(msg)
        except BusClosed:  # a handler still running as the service stops: the message has no one to go to
            self.ctx.log.debug("dropped a message on %s: the bus is closing", route.rel)

    def refuse(self, why: str, rel_key: str) -> None:
        """A message the adapters cannot draw: logged and reported on ``viz/event/error``."""
        self.ctx.log.warning("%s: %s", rel_key, why)
        self.ctx.bus.report_error(Error(code="invalid_request", message=f"{rel_key}: {why}", service="viz"))

    def relay(self, route: Route, adapt: Callable[[M, int], Message]) -> Callable[[M], None]:
        """A handler that publishes ``adapt(msg, now_ns)`` on ``route``."""
        def handle(msg: M) -> None:
            self.put(route, adapt(msg, time.time_ns()))
        return handle

    def on_joints(self, js: JointStates) -> None:
        with self._lock:
            self._q_rad = js.position_rad

    def publish_tf(self) -> None:
        """The whole frame tree from the latest joints, if any have arrived yet."""
        with self._lock:
            if self._q_rad is None:
                return
            msg = adapters.frame_transforms(self.arm, self._q_rad, self.frames.tool, self.frames.objects(),
                                            time.time_ns())
        self.put(viz.TF, msg)

    def tf_loop(self) -> None:
        """Publish the frame tree at ``tf_hz`` of wall time. A timer, not the joints' arrival, sets the
        rate: a busy sim delivers its 50 Hz of sim time in bursts, and a throttle on arrivals passes
        one message per burst (measured: 6 Hz of transforms from 22 Hz of joints)."""
        period = 1.0 / self.cfg.tf_hz
        next_t = time.monotonic()
        while not self._stop_tf.wait(max(next_t - time.monotonic(), 0.0)):
            self.publish_tf()
            next_t = max(next_t + period, time.monotonic() - period)

    def start(self) -> None:
        self._tf_thread.start()

    def stop(self) -> None:
        """Stop the transform timer before the bus closes its publishers."""
        self._stop_tf.set()
        self._tf_thread.join(5.0)

    def on_tool(self, tool: ToolState) -> None:
        with self._lock:
            self.frames.on_tool(tool)
            changed = tool.mounted != self._mounted
            self._mounted = tool.mounted
        if changed:
            self.put(viz.ROBOT, adapters.robot_scene(self.arm, tool, self.tools, time.time_ns()))

    def on_world(self, world: WorldState) -> None:
        with self._lock:
            self.frames.on_world(world)
            self.world = world
        self.put(viz.SCENE, adapters.world_scene(world, self.layout, time.time_ns()))

    def on_frame(self, camera: str, item: tuple[FrameHeader, bytes]) -> None:
        header, data = item
        try:
            img = adapters.compressed_image(header, data, time.time_ns(), fmt=self.cfg.image_format,
                                            jpeg_quality=self.cfg.jpeg_quality)
        except ValueError as exc:
            self.refuse(str(exc), sim.CAMERAS[camera].rel)
            return
        self.put(viz.CAMERAS[camera], img)

    def on_executing(self, ex: skills.Executing) -> None:
        try:
            msg = adapters.plan_scene(self.arm, ex.plan, ex.goal_id, time.time_ns())
        except ValueError as exc:
            self.refuse(str(exc), skills.EXECUTING.rel)
            return
        with self._lock:
            self.plan_goal = ex.goal_id
        self.put(viz.PLAN, msg)

    def on_done(self, done: skills.SkillDone) -> None:
        self.put(viz.LOG, adapters.log_of_skill_done(done, time.time_ns()))
        with self._lock:
            ended = done.goal_id == self.plan_goal
            if ended:
                self.plan_goal = None
        if ended:
            self.put(viz.PLAN, adapters.clear_scene(time.time_ns()))

    def tick(self, _: ServiceContext) -> None:
        with self._lock:
            tool, world = self.frames.tool, self.world
        now = time.time_ns()
        self.put(viz.ROBOT, adapters.robot_scene(self.arm, tool, self.tools, now))
        self.put(viz.SCENE, adapters.world_scene(world, self.layout, now))


def setup(ctx: ServiceContext) -> Callable[[ServiceContext], None]:
    """Parse the config and subscribe to what the adapters turn into Foxglove messages."""
    cfg = VizConfig.from_env(ctx.env)
    v = Viz(ctx, cfg)
    bus = ctx.bus
    bus.subscribe(sim.JOINTS, v.on_joints)
    bus.subscribe(sim.TOOL, v.on_tool)
    bus.subscribe(perception.WORLD_STATE_EVENT, v.on_world)
    bus.subscribe(sim.CAM1, functools.partial(v.on_frame, "cam1"))
    bus.subscribe(sim.CAM2, functools.partial(v.on_frame, "cam2"))
    bus.subscribe(skills.EXECUTING, v.on_executing)
    bus.subscribe(skills.DONE, v.on_done)
    bus.subscribe(skills.PROGRESS, v.relay(viz.LOG, adapters.log_of_skill_progress))
    bus.subscribe(executive.PROGRESS, v.relay(viz.LOG, adapters.log_of_run_progress))
    # every service's errors: the route's type (Error) is the same for all of them
    bus.subscribe(error_route("viz"), v.relay(viz.LOG, adapters.log_of_error), key=f"{bus.cfg.root}/*/event/error")
    bus.subscribe(sim.SCALE_RAW, v.relay(viz.SCALE, adapters.scale_plot))
    bus.subscribe(sim.HOTPLATE_RAW, v.relay(viz.HOTPLATE, adapters.hotplate_plot))
    v.start()
    ctx.on_stop.append(v.stop)
    ctx.log.info("viz ready: tf_hz=%g images=%s", cfg.tf_hz, cfg.image_format)
    v.tick(ctx)
    return v.tick


ENVIRONMENT: tuple[tuple[str, str], ...] = (
    ("AUTOCHEM_VIZ_TF_HZ", "frame transforms per second, 10..50 (default 20)"),
    ("AUTOCHEM_VIZ_IMAGE_FORMAT", "jpeg (default) or png for the camera images"),
    ("AUTOCHEM_VIZ_JPEG_QUALITY", "1..100 (default 85)"),
)
"""The variables of the module docstring, for ``python -m services.viz --help``."""


def main() -> int:
    return run_service("viz", setup, summary="the lab as Foxglove messages on viz/* (transforms, scene, images, logs, "
                       "plots)", variables=ENVIRONMENT)

