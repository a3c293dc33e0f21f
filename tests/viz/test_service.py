"""The viz service over a loopback bus: a frame it cannot encode is reported, and it goes on serving."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from schemas import viz
from schemas.base import Error, Header, Ping
from schemas.keys import error_route, ping_route
from schemas.sim import CAM1, FrameHeader
from services.runtime.bus import Bus
from services.runtime.config import BusConfig
from services.runtime.local import Router, spawn_service, start_router, stop_process, wait_alive
from tests.waits import wait_subscribed, wait_until


@pytest.fixture
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop_process(r.proc)


def test_a_frame_that_does_not_match_its_header_is_reported_and_viz_keeps_serving(router: Router) -> None:
    vz = spawn_service("services.viz", router)
    try:
        with Bus.open(BusConfig(service="sim", endpoint=router.endpoint)) as bus:
            wait_alive(bus, "viz", vz, 60)
            errors: list[Error] = []
            logs: list[viz.Log] = []
            bus.subscribe(error_route("viz"), errors.append)
            bus.subscribe(viz.LOG, logs.append)
            wait_subscribed(bus.session, bus.key(CAM1))
            bus.publisher(CAM1).put_binary(FrameHeader(header=Header(), camera="cam1", width_px=4, height_px=2),
                                           b"\x00" * 5, encoding="image/raw;rgb8")
            err = wait_until(lambda: errors and errors[0], 15, "the error event")
            assert err.code == "invalid_request" and err.service == "viz"
            assert "sim/state/cam1: cam1: 5 bytes for a 4x2 rgb8 frame, expected 24" in err.message
            log = wait_until(lambda: [x for x in logs if x.level == 4], 15, "the error as a log")[0]
            assert log.name == "viz" and "expected 24" in log.message
            assert bus.call(ping_route("viz"), Ping(payload="still"), timeout_s=10).payload == "still"
    finally:
        assert stop_process(vz) == 0
