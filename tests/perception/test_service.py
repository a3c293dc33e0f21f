"""``python -m services.perception`` over a real loopback router, fed by an in-test fake sim.

The fake sim is a bus of service ``sim`` in this process: it publishes the Lab's renders of the
default scene on the camera routes (rgb8 payload, ``FrameHeader`` attachment), serves
``sim/rpc/capture``, and publishes raw scale samples on sim time.
"""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import threading
import time
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest
import torch

from schemas.base import Error, Header, Ping
from schemas.keys import error_route, health_route, ping_route
from schemas.perception import SCALE, WORLD_STATE, WORLD_STATE_EVENT, ScaleReading, WorldState, WorldStateRequest
from schemas.sim import CAPTURE, CaptureReply, CaptureRequest, FrameHeader, ScaleRaw
from schemas.table import route_for
from services.perception.filters import SCALE_FILTER
from services.perception.geometry import pose_to_T
from services.perception.service import PerceptionServiceConfig, frame_route
from services.perception.tags import TagRegistry
from services.perception.world_state import pose_error
from services.runtime import ConfigError
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig
from tests.conftest import Router, spawn, stop
from tests.waits import wait_heard, wait_subscribed, wait_until

torch.set_num_threads(1)

REG = TagRegistry()
ALL = tuple(sorted(REG.by_object))
STAMP_NS = 1_500_000_000
OLD_STAMP_NS = 1_000_000_000


@dataclasses.dataclass(frozen=True)
class Rendered:
    frames: dict[str, np.ndarray]
    T_obj: dict[str, np.ndarray]


@pytest.fixture(scope="module")
def rendered() -> Rendered:
    from services.sim.lab import Lab

    lab = Lab()
    try:
        lab.reset(None)
        frames = {c: lab.render(c) for c in ("cam1", "cam2")}
        T = {o.object_id: pose_to_T(o.T_base_obj) for o in lab.poses(ALL).objects}
        return Rendered(frames, T)
    finally:
        lab.close()


class FakeSim:
    """Camera frames and raw sensors as the sim service would publish them, except that its frames
    go out with BLOCK congestion control: the sim's are lossy, and a busy machine drops one now and
    then, but each fake frame is sent once and a test here waits for that one."""

    def __init__(self, bus: Bus, rendered: Rendered) -> None:
        self.bus, self.rendered = bus, rendered
        self.pubs = {c: bus.publisher(dataclasses.replace(frame_route(c), lossy=False)) for c in rendered.frames}
        self.captures = 0
        self.cameras = tuple(rendered.frames)

    def publish(self, cams: tuple[str, ...] | None = None, stamp_ns: int = STAMP_NS) -> None:
        for c in cams or self.cameras:
            img = self.rendered.frames[c]
            h, w, _ = img.shape
            hdr = FrameHeader(header=Header(stamp_ns=stamp_ns), camera=c, width_px=w, height_px=h)
            self.pubs[c].put_binary(hdr, img.tobytes(), encoding="image/rgb8")

    def publish_bad(self, cam: str) -> None:
        """A frame that perception must refuse (2x2 px against its calibration) and report."""
        hdr = FrameHeader(header=Header(stamp_ns=STAMP_NS), camera=cam, width_px=2, height_px=2)
        self.pubs[cam].put_binary(hdr, bytes(12), encoding="image/rgb8")

    def wait_subscribed(self) -> None:
        """Block until perception's frame subscriptions are known here, so no frame is sent to nobody."""
        for c in self.cameras:
            wait_subscribed(self.bus.session, self.bus.key(frame_route(c)))

    def wait_taken(self, errors: list[Error]) -> None:
        """Block until perception has taken in every frame published so far. Each camera's frames
        are handled in order on one worker, so once a bad frame sent after them is reported (on
        perception's error event, collected into ``errors``), the ones before it are in its store.
        The bad frame is sent again until a report arrives: the first may go out before perception
        knows the subscription to its error event."""
        for c in self.cameras:
            wait_until(lambda c=c: any(e.field == c for e in errors) or self.publish_bad(c), timeout_s=20,
                       what=f"perception to report a bad {c} frame", poll_s=0.1)

    def serve_capture(self) -> None:
        def on_capture(req: CaptureRequest) -> CaptureReply:
            self.captures += 1
            self.publish()
            hdrs = tuple(
                FrameHeader(header=Header(stamp_ns=STAMP_NS), camera=c, width_px=1280, height_px=960)
                for c in self.cameras
            )
            return CaptureReply(header=Header(stamp_ns=STAMP_NS), frames=hdrs)

        self.bus.serve(CAPTURE, on_capture)


def start_perception(router: Router, **env: str) -> subprocess.Popen[bytes]:
    p = spawn("services.perception", router, **env)
    with Bus.open(BusConfig(service="executive", endpoint=router.endpoint)) as bus:
        deadline = time.monotonic() + 30
        while True:
            try:
                bus.call(ping_route("perception"), Ping(), timeout_s=1)
                return p
            except RpcError:
                assert p.poll() is None, p.stdout.read().decode() if p.stdout else "exited"
                assert time.monotonic() < deadline, "perception never answered ping"
                time.sleep(0.2)


@pytest.fixture
def sim_bus(router: Router) -> Iterator[Bus]:
    with Bus.open(BusConfig(service="sim", endpoint=router.endpoint)) as bus:
        yield bus


def check_poses(ws: WorldState, rendered: Rendered) -> None:
    assert ws.ok, [e.message for e in ws.errors]
    assert sorted(o.id for o in ws.objects) == list(ALL)
    for o in ws.objects:
        pe, re = pose_error(pose_to_T(o.pose), rendered.T_obj[o.id])
        if o.source == "fused":
            assert pe <= 3.0 and re <= 1.0, (o.id, pe, re)
        else:
            assert pe <= 5.0, (o.id, pe)
    assert sum(o.source == "fused" for o in ws.objects) >= 10


def test_world_state_via_capture(router: Router, sim_bus: Bus, rendered: Rendered) -> None:
    sim = FakeSim(sim_bus, rendered)
    sim.serve_capture()
    p = start_perception(router, AUTOCHEM_PERCEPTION_FRAME_WAIT_S="10")
    try:
        events: list[WorldState] = []
        errors: list[Error] = []
        sim_bus.subscribe(WORLD_STATE_EVENT, events.append)
        sim_bus.subscribe(error_route("perception"), errors.append)
        sim.wait_subscribed()
        sim.publish(stamp_ns=OLD_STAMP_NS)  # frames from before the request must not be the ones used
        # perception holds them, and (declarations arrive in order) knows the event subscription too
        sim.wait_taken(errors)
        before = sim.captures
        ws = sim_bus.call(WORLD_STATE, WorldStateRequest(header=Header(request_id="r1"), targets=("beaker_A",),
                                                         required=ALL), timeout_s=20)
        assert sim.captures == before + 1
        check_poses(ws, rendered)
        assert ws.header.stamp_ns == STAMP_NS and ws.header.request_id == "r1"  # the captured frames' stamp
        assert next(o for o in ws.objects if o.id == "beaker_A").inflate_m == 0.0
        assert {o.inflate_m for o in ws.objects if o.id != "beaker_A"} == {0.01}
        wait_until(lambda: events, timeout_s=5, what="the world-state event")
        assert events == [ws]
    finally:
        assert stop(p) == 0


def test_world_state_waits_for_new_frames_or_names_the_missing_camera(
    router: Router, sim_bus: Bus, rendered: Rendered
) -> None:
    sim = FakeSim(sim_bus, rendered)
    p = start_perception(router, AUTOCHEM_PERCEPTION_CAPTURE="0", AUTOCHEM_PERCEPTION_FRAME_WAIT_S="2")
    try:
        errors: list[Error] = []
        sim_bus.subscribe(error_route("perception"), errors.append)
        sim.wait_subscribed()
        sim.publish()  # old frames: a request must not be answered from these
        sim.wait_taken(errors)
        with pytest.raises(RpcError) as exc:
            sim_bus.call(WORLD_STATE, WorldStateRequest(required=ALL), timeout_s=10)
        assert exc.value.error.code == "unavailable" and "no new frame from cam1, cam2" in exc.value.error.message

        stop_pub = threading.Event()

        def periodic(cams: tuple[str, ...]) -> None:
            while not stop_pub.wait(0.2):
                sim.publish(cams)

        t = threading.Thread(target=periodic, args=(("cam1",),), daemon=True)
        t.start()
        t0 = time.monotonic()
        with pytest.raises(RpcError) as exc:
            sim_bus.call(WORLD_STATE, WorldStateRequest(required=ALL), timeout_s=10)
        waited = time.monotonic() - t0
        stop_pub.set()
        t.join()
        err = exc.value.error
        # perception's own answer at its 2 s bound (the call's 10 s timeout would be code "timeout")
        assert err.code == "unavailable" and err.service == "perception" and err.field == "cameras"
        assert "timed out: no new frame from cam2 within 2 s" in err.message and "got: cam1" in err.message
        assert waited >= 2.0  # it waited its whole bound for cam2 (the call began before its clock did)

        stop_pub.clear()
        t = threading.Thread(target=periodic, args=(("cam1", "cam2"),), daemon=True)
        t.start()
        ws = sim_bus.call(WORLD_STATE, WorldStateRequest(required=ALL), timeout_s=10)
        stop_pub.set()
        t.join()
        check_poses(ws, rendered)
    finally:
        assert stop(p) == 0


def test_malformed_requests_get_typed_errors(router: Router, sim_bus: Bus) -> None:
    p = start_perception(router, AUTOCHEM_PERCEPTION_CAPTURE="0", AUTOCHEM_PERCEPTION_FRAME_WAIT_S="0.5")
    try:
        key = WORLD_STATE.key()
        for payload, code, field in ((b'{"targets": 5}', "validation", "targets"), (b"{not json", "decode", None)):
            replies = list(sim_bus.session.get(key, payload=payload, timeout=5))
            assert len(replies) == 1 and replies[0].err is not None
            err = msgspec.json.decode(replies[0].err.payload.to_bytes(), type=Error)
            assert (err.code, err.field, err.service) == (code, field, "perception"), err
    finally:
        assert stop(p) == 0


def test_filtered_scale_stream_rate_and_delay(router: Router, sim_bus: Bus) -> None:
    p = start_perception(router, AUTOCHEM_PERCEPTION_CAPTURE="0")
    try:
        got: list[ScaleReading] = []
        sim_bus.subscribe(SCALE, got.append)
        wait_heard(sim_bus, health_route("perception"))  # perception knows the subscription
        raw = sim_bus.publisher(route_for("sim/state/scale"))
        wait_subscribed(sim_bus.session, raw.key)  # and this session knows perception's
        # 100 Hz raw samples (twice the filter's 50 Hz) of a 10 g/s ramp, as fast as the bus takes them
        slope_g_s, n = 10.0, 400
        for i in range(n):
            raw.put(ScaleRaw(header=Header(stamp_ns=i * 10_000_000), mass_g=slope_g_s * i * 0.01, stable=False))
        wait_until(lambda: len(got) >= n // 2, timeout_s=10, what=f"{n // 2} filtered readings")
        stamps = np.array([m.header.stamp_ns for m in got])
        # ticks at 0, 20, ..., 3980 ms; the last completes with the sample at 3990 ms
        assert len(got) == n // 2
        assert np.all(np.diff(stamps) == 20_000_000)
        delay = SCALE_FILTER.predicted_delay_s()
        assert all(m.delay_s == pytest.approx(delay) for m in got)
        tail = got[len(got) // 2 :]
        lag = np.mean([(slope_g_s * m.header.stamp_ns * 1e-9 - m.mass_g) / slope_g_s for m in tail])
        assert lag == pytest.approx(delay, abs=1e-3)
        assert not got[-1].settled and got[-1].raw_g == pytest.approx(slope_g_s * 3.98)
    finally:
        assert stop(p) == 0


def test_bad_configuration_names_the_variable(router: Router, tmp_path: pathlib.Path) -> None:
    p = spawn("services.perception", router, AUTOCHEM_PERCEPTION_FUSION="median")
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 2 and b"AUTOCHEM_PERCEPTION_FUSION" in out and b"triangulate" in out
    for env, name in (
        ({"AUTOCHEM_PERCEPTION_INFLATE_M": "wide"}, "AUTOCHEM_PERCEPTION_INFLATE_M"),
        ({"AUTOCHEM_PERCEPTION_INFLATE_M": "0.5"}, "AUTOCHEM_PERCEPTION_INFLATE_M"),
        ({"AUTOCHEM_PERCEPTION_CALIBRATION": str(tmp_path / "none.json")}, "AUTOCHEM_PERCEPTION_CALIBRATION"),
        ({"AUTOCHEM_PERCEPTION_CAPTURE": "yes"}, "AUTOCHEM_PERCEPTION_CAPTURE"),
        ({"AUTOCHEM_PERCEPTION_FRAME_WAIT_S": "0"}, "AUTOCHEM_PERCEPTION_FRAME_WAIT_S"),
    ):
        with pytest.raises(ConfigError, match=name):
            PerceptionServiceConfig.from_env(env)
    (tmp_path / "bad.json").write_text('{"cameras": {"cam1": {}}}')
    cfg = PerceptionServiceConfig.from_env({"AUTOCHEM_PERCEPTION_CALIBRATION": str(tmp_path / "bad.json")})
    with pytest.raises(ConfigError, match="AUTOCHEM_PERCEPTION_CALIBRATION"):
        cfg.load_calibration()
    ok = PerceptionServiceConfig.from_env({"AUTOCHEM_PERCEPTION_INFLATE_M": "0.02", "AUTOCHEM_PERCEPTION_FUSION": "eq2"})
    assert (ok.inflate_m, ok.fusion, ok.capture) == (0.02, "eq2", True)
