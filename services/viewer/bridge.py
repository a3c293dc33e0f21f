"""The live view: a Foxglove WebSocket server whose channels are the bus's ``viz/*`` routes.

    python -m services.viewer                          # ws://127.0.0.1:8765, for Foxglove or Lichtblick
    python -m services.viewer --host 0.0.0.0 --port 9000 --endpoint tcp/10.0.0.5:7447

Each route of ``schemas.viz`` is one channel, its topic the full Zenoh key (``lab/viz/state/tf``),
as in a recording, so a layout made on the live view opens a replay too. Payloads go through
verbatim (they are the viz service's JSON); the schema is the one the recorder writes (Foxglove's
own for ``foxglove.*``). The server binds loopback unless told otherwise: the bus has no access
control, and neither has this view.
"""

from __future__ import annotations

import argparse
import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import foxglove
import zenoh

from schemas import viz
from schemas.jsonschema import schema_bytes
from schemas.keys import Route
from services.runtime import ConfigError, ServiceContext, run_service
from services.runtime.usage import epilog

DEFAULT_PORT = 8765
EXIT_CODES = ((0, "clean stop (SIGINT or SIGTERM)"),
              (2, "bad usage or bad configuration, or the WebSocket port cannot be listened on"),
              (3, "no router within AUTOCHEM_CONNECT_TIMEOUT_S"))
_STOP = object()


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m services.viewer",
                                description="Serve the lab's Foxglove channels (viz/*) live over the Foxglove "
                                            "WebSocket protocol, for Foxglove or Lichtblick to connect to.",
                                epilog=epilog(exit_codes=EXIT_CODES), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, loopback only)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port to listen on (default {DEFAULT_PORT})")
    p.add_argument("--endpoint", help="the Zenoh router (default: AUTOCHEM_ZENOH_ENDPOINT)")
    p.add_argument("--root", help="the bus root (default: AUTOCHEM_BUS_ROOT, lab)")
    args = p.parse_args(argv)
    if not 0 <= args.port <= 65535:
        p.error(f"--port must be in 0..65535, got {args.port}")
    return args


def channel_for(route: Route, root: str, context: foxglove.Context) -> foxglove.Channel:
    """A JSON channel for ``route`` on its full key, with the schema the recorder writes."""
    tp = route.type
    schema = foxglove.Schema(name=tp.schema_name(), encoding="jsonschema", data=schema_bytes(tp))
    return foxglove.Channel(route.key(root), schema=schema, message_encoding="json", context=context,
                            metadata={"route": route.rel})


def make_setup(args: argparse.Namespace) -> Callable[[ServiceContext], None]:
    def setup(ctx: ServiceContext) -> None:
        root = ctx.bus.cfg.root
        context = foxglove.Context()
        channels = {r.key(root): channel_for(r, root, context) for r in viz.ROUTES}
        try:
            server = foxglove.start_server(name="autochem", host=args.host, port=args.port, context=context)
        except Exception as exc:  # the SDK raises its own error types for a port in use or a bad host
            raise ConfigError(f"cannot listen on {args.host}:{args.port}: {exc}") from None
        q: queue.SimpleQueue[Any] = queue.SimpleQueue()

        def forward() -> None:
            while True:
                item = q.get()
                if item is _STOP:
                    return
                key, payload, t_ns = item
                ch = channels.get(key)
                if ch is not None:
                    ch.log(payload, log_time=t_ns)

        worker = threading.Thread(target=forward, name="viewer-forward", daemon=True)
        worker.start()

        def on_sample(s: zenoh.Sample) -> None:  # only enqueue: no Zenoh or Foxglove call in the callback
            q.put((str(s.key_expr), s.payload.to_bytes(), time.time_ns()))

        sub = ctx.bus.session.declare_subscriber(f"{root}/viz/**", on_sample)

        def stop() -> None:
            sub.undeclare()
            q.put(_STOP)
            worker.join(5.0)
            server.stop()
            for ch in channels.values():
                ch.close()
            del keep_alive[:]

        # the SDK closes every channel of a Context that is garbage-collected: hold it until the stop
        keep_alive: list[object] = [context]

        ctx.on_stop.append(stop)
        ctx.log.info("viewer on ws://%s:%d (%d channels from %s/viz/**); open it in Foxglove or Lichtblick",
                     args.host, server.port, len(channels), root)
    return setup


def main(argv: list[str] | None = None) -> int:
    """Serve until SIGINT/SIGTERM. Exit codes: 0 stopped, 2 bad usage or configuration, 3 no router."""
    args = parse_args(argv)
    env = dict(os.environ)
    if args.endpoint:
        env["AUTOCHEM_ZENOH_ENDPOINT"] = args.endpoint
    if args.root:
        env["AUTOCHEM_BUS_ROOT"] = args.root
    return run_service("viewer", make_setup(args), env, argv=())  # its own parser has read the arguments
