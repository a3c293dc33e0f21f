"""The live view: ``python -m services.viewer`` (and ``autochem view``, which runs it) on a free port,
a WebSocket client speaking the Foxglove protocol (subprotocol ``foxglove.sdk.v1``), channel
advertisements and messages from the bus."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import pytest
import websockets

from services.runtime.bus import Bus
from services.runtime.config import BusConfig
from services.runtime.local import Router, free_port, spawn_service, start_router, stop_process, wait_alive
from tests.viz.foxglove_schemas import validate

MESSAGE_DATA = 0x01  # binary opcode of a server -> client message (then u32 subscription id, u64 log time)


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    r = start_router()
    yield r
    stop_process(r.proc)


async def session(port: int, wanted: dict[str, str], timeout_s: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """Connect, read the advertisements, subscribe to ``wanted`` topics (topic -> schema name) and
    return (the advertised channels by topic, the first message of each wanted topic, decoded)."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                  max_size=None) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        channels: dict[str, Any] = {}
        got: dict[str, Any] = {}
        sub_topic: dict[int, str] = {}

        async def loop() -> None:
            info_seen = False
            while len(got) < len(wanted):
                frame = await ws.recv()
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "serverInfo":
                        info_seen = True
                    elif msg["op"] == "advertise":
                        for ch in msg["channels"]:
                            channels[ch["topic"]] = ch
                            if ch["topic"] in wanted and ch["topic"] not in sub_topic.values():
                                sid = len(sub_topic) + 1
                                sub_topic[sid] = ch["topic"]
                                await ws.send(json.dumps({"op": "subscribe",
                                                          "subscriptions": [{"id": sid, "channelId": ch["id"]}]}))
                    continue
                assert info_seen, "a message came before serverInfo"
                assert frame[0] == MESSAGE_DATA
                sid, _log_ns = struct.unpack_from("<IQ", frame, 1)
                topic = sub_topic[sid]
                got.setdefault(topic, json.loads(frame[13:]))

        await asyncio.wait_for(loop(), timeout_s)
        return channels, got


async def old_subprotocol(port: int) -> None:
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"]):
        pass


@pytest.mark.parametrize("command", ["python -m services.viewer", "autochem view"])
def test_the_viewer_serves_the_viz_channels_over_the_foxglove_websocket_protocol(router: Router, command: str) -> None:
    port = free_port()
    sim = spawn_service("services.sim", router, env={"AUTOCHEM_SIM_RTF": "1", "AUTOCHEM_SIM_CAMERA_HZ": "0",
                                                     "MUJOCO_GL": "egl"})
    vz = spawn_service("services.viz", router)
    viewer = (spawn_service("services.viewer", router, "--port", str(port)) if command.startswith("python")
              else spawn_service("services", router, "view", "--ws-port", str(port)))  # autochem's module
    try:
        with Bus.open(BusConfig(service="skills", endpoint=router.endpoint)) as bus:
            for name, p in (("sim", sim), ("viz", vz), ("viewer", viewer)):
                wait_alive(bus, name, p, 120)
        wanted = {"lab/viz/state/scene": "foxglove.SceneUpdate", "lab/viz/state/tf": "foxglove.FrameTransforms"}
        channels, got = asyncio.run(session(port, wanted, 60))
        with pytest.raises(websockets.InvalidStatus, match="HTTP 400"):  # the older name is refused (docs/viewing.md)
            asyncio.run(asyncio.wait_for(old_subprotocol(port), 30))
    finally:
        # every process is stopped before any code is checked: one that failed must not leave the others running
        codes = {name: stop_process(p) for name, p in (("viewer", viewer), ("viz", vz), ("sim", sim))}
    assert codes == {"viewer": 0, "viz": 0, "sim": 0}, codes
    for topic, name in wanted.items():
        ch = channels[topic]
        assert (ch["schemaName"], ch["encoding"], ch.get("schemaEncoding")) == (name, "json", "jsonschema")
        validate(name, got[topic])
    assert {"lab/viz/state/cam1", "lab/viz/state/robot", "lab/viz/event/log"} <= set(channels)
    assert "cell/G12" in {e["id"] for e in got["lab/viz/state/scene"]["entities"]}
    assert "fr5_link6" in {t["child_frame_id"] for t in got["lab/viz/state/tf"]["transforms"]}


def test_the_viewer_answers_help_and_refuses_a_bad_port(router: Router) -> None:
    out = subprocess.run([sys.executable, "-m", "services.viewer", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--port" in out.stdout and "127.0.0.1" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "services.viewer", "--port", "70000"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "--port must be in 0..65535" in bad.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        busy = subprocess.run([sys.executable, "-m", "services.viewer", "--port", str(port)], env=router.env(),
                              capture_output=True, text=True, timeout=60)
    assert busy.returncode == 2 and f"cannot listen on 127.0.0.1:{port}" in busy.stderr
