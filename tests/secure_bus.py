"""A router with mutual TLS and the access control on, and sessions that present one identity each."""

from __future__ import annotations

import os
import pathlib
import socket
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import zenoh

from services.runtime.config import BusConfig, TlsIdentity, zenoh_config
from services.runtime.local import free_port, stop_process
from tests.waits import wait_until


def _accepts(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex((host, port)) == 0


ROOT = pathlib.Path(__file__).resolve().parent.parent  # this checkout's services, wherever pytest runs


@dataclass
class SecureRouter:
    port: int
    proc: subprocess.Popen[bytes]
    certs: pathlib.Path
    host: str = "127.0.0.1"

    @property
    def endpoint(self) -> str:
        return f"tls/{self.host}:{self.port}"

    def stop(self) -> None:
        stop_process(self.proc)

    def output(self) -> str:
        return self.proc.stdout.read().decode("utf-8", "replace") if self.proc.stdout else ""


def router_env(certs: pathlib.Path, listen: str, connect: Sequence[str] = ()) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")}
    env.update(AUTOCHEM_CERTS_DIR=str(certs), AUTOCHEM_ROUTER_LISTEN=listen, AUTOCHEM_ROUTER_CONNECT=",".join(connect),
               PYTHONUNBUFFERED="1")
    return env


def start_secure_router(certs: pathlib.Path, port: int | None = None, host: str = "127.0.0.1") -> SecureRouter:
    """``python -m services.router`` with ``certs``, listening on ``tls/host:port``, once it accepts."""
    port = port or free_port()
    proc = subprocess.Popen([sys.executable, "-m", "services.router"],
                            env=router_env(certs, f"tls/{host}:{port}"), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        wait_until(lambda: _accepts(host, port) or proc.poll() is not None, 15.0, f"a router on {host}:{port}")
        if proc.poll() is not None:
            raise TimeoutError
    except (TimeoutError, AssertionError):
        stop_process(proc)
        raise AssertionError(f"the router did not listen:\n{proc.stdout.read().decode() if proc.stdout else ''}"
                             ) from None
    return SecureRouter(port, proc, certs, host)


def identity_config(certs: pathlib.Path, identity: str, endpoint: str) -> BusConfig:
    return BusConfig(service=identity, endpoint=endpoint, tls=TlsIdentity(identity, certs), connect_timeout_s=5.0)


def open_as(certs: pathlib.Path, identity: str, endpoint: str) -> zenoh.Session:
    """A client session that presents ``identity``'s certificate. Raises zenoh.ZError when refused."""
    return zenoh.open(zenoh_config(identity_config(certs, identity, endpoint)))
