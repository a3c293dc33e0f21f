"""Health probe used by compose healthchecks and the local launcher.

    python -m services.probe router      # exit 0 when a client session to the router opens
    python -m services.probe heartbeat   # exit 0 when lab/heartbeat/rpc/ping answers

The endpoint and root come from the same environment variables as the services. Exit codes:
0 healthy, 1 not answering, 2 bad arguments or configuration.
"""

from __future__ import annotations

import os
import sys

from schemas.base import Ping
from schemas.keys import SERVICES, ping_route
from services.runtime.bus import Bus, BusUnavailable, RpcError
from services.runtime.config import BusConfig, ConfigError
from services.runtime.usage import service_parser

EXIT_CODES = ((0, "healthy"), (1, "not answering (or no router)"), (2, "bad arguments or bad configuration"))


def probe(service: str, cfg: BusConfig, timeout_s: float, liveliness: bool = False) -> tuple[bool, str]:
    """(healthy, one-line reason). ``liveliness``: the token is enough (for the recorder, which
    serves no rpc so that it never records its own health traffic)."""
    try:
        bus = Bus.open(cfg)
    except BusUnavailable as exc:
        return False, str(exc)
    with bus:
        if service == "router":
            return True, f"router answers at {cfg.endpoint}"
        if liveliness:
            alive = service in bus.alive_services(timeout_s)
            return alive, f"{service} is {'alive' if alive else 'not alive (no liveliness token)'}"
        try:
            pong = bus.call(ping_route(service), Ping(payload="probe"), timeout_s=timeout_s)
        except RpcError as exc:
            return False, exc.error.message
        return True, f"{service} answers (up {pong.uptime_s:.1f} s)"


def main(argv: list[str] | None = None) -> int:
    ap = service_parser("python -m services.probe", "health probe: does this service answer on the bus?",
                        exit_codes=EXIT_CODES)
    ap.add_argument("service", choices=SERVICES)
    ap.add_argument("--timeout", type=float, default=2.0, help="seconds to wait (default 2)")
    ap.add_argument("--liveliness", action="store_true", help="healthy when its liveliness token is present")
    args = ap.parse_args(argv)
    env = dict(os.environ)
    env.setdefault("AUTOCHEM_CONNECT_TIMEOUT_S", str(args.timeout))
    try:
        # it presents the certificate of the service it probes (compose runs it beside that service)
        cfg = BusConfig.from_env("probe", env, identity=args.service)
    except ConfigError as exc:
        print(f"probe: {exc}", file=sys.stderr)
        return 2
    ok, why = probe(args.service, cfg, args.timeout, args.liveliness)
    print(f"probe: {why}", file=sys.stderr if not ok else sys.stdout)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
