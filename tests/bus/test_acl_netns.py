"""Two routers in two Linux network namespaces, linked over mutual TLS, the access control in force across.

This namespace: router A on a veth address, and a skills service on it. A namespace of its own:
router B, linked to A over the veth pair, and clients that reach the skills only through B. The
executive's call passes; the same call as the viewer is refused (by B, which enforces the same rules
on its clients; A lets the other router's link through). The namespace and the veth pair are created
here and removed in a finalizer; the test skips only where ``ip netns`` cannot be used.
"""

from __future__ import annotations

import json
import os
import pathlib
import random
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh

from schemas import skills
from services.certs import ensure_certs
from services.runtime.local import free_port, stop_process
from tests.secure_bus import open_as, router_env, start_secure_router

ROOT = pathlib.Path(__file__).resolve().parents[2]

# run inside the namespace: query KEY as IDENTITY through ENDPOINT until an answer comes (or TRIES
# run out, a quarter of a second apart), print the answers as a JSON list
CLIENT = """
import json, sys, time, zenoh
from services.runtime.config import BusConfig, TlsIdentity, zenoh_config
certs, identity, endpoint, key, tries = sys.argv[1:6]
cfg = BusConfig(service=identity, endpoint=endpoint, tls=TlsIdentity(identity, __import__("pathlib").Path(certs)))
for attempt in range(60):
    try:
        s = zenoh.open(zenoh_config(cfg))
        break
    except zenoh.ZError:
        time.sleep(0.25)
else:
    sys.exit("could not connect to " + endpoint)
with s:
    got = []
    for _ in range(int(tries)):
        got = [r.ok.payload.to_bytes().decode() for r in s.get(key, payload=b"{}", timeout=1.0) if r.ok is not None]
        if got:
            break
        time.sleep(0.25)  # polls: B learns of the skills' queryable through A a moment after it links
    print(json.dumps(got))
"""


@dataclass(frozen=True)
class Netns:
    name: str
    host_ip: str  # this namespace's end of the veth pair
    ns_ip: str  # the other namespace's end


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", "netns", "exec", ns, "ip", *args] if ns else ["ip", *args]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
    if r.returncode:
        raise RuntimeError(f"{' '.join(cmd)}: {r.stderr.strip()}")


@pytest.fixture
def netns() -> Iterator[Netns]:
    if shutil.which("ip") is None:
        pytest.skip("no ip command (iproute2)")
    n = random.randrange(1, 250)
    name, va, vb = f"autochem-acl-{os.getpid()}-{n}", f"aca{os.getpid() % 10000}x{n}", f"acb{os.getpid() % 10000}x{n}"
    net = f"10.{random.randrange(200, 250)}.{n}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True, timeout=20)
    if r.returncode:
        pytest.skip(f"ip netns is unavailable here: {r.stderr.strip()}")
    try:
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        _ip("link", "set", vb, "netns", name)
        _ip("addr", "add", f"{net}.1/30", "dev", va)
        _ip("link", "set", va, "up")
        _ip("addr", "add", f"{net}.2/30", "dev", vb, ns=name)
        _ip("link", "set", vb, "up", ns=name)
        _ip("link", "set", "lo", "up", ns=name)
        yield Netns(name, f"{net}.1", f"{net}.2")
    finally:
        subprocess.run(["ip", "link", "del", va], capture_output=True, timeout=20)
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=20)


def _output(p: subprocess.Popen[bytes]) -> str:
    return p.stdout.read().decode("utf-8", "replace") if p.stdout else ""


def _in_ns(ns: Netns, *argv: str) -> list[str]:
    return ["ip", "netns", "exec", ns.name, *argv]


@pytest.mark.timeout(180)
def test_the_access_control_holds_across_two_routers_in_two_namespaces(netns: Netns, tmp_path: pathlib.Path) -> None:
    certs = tmp_path / "certs"
    # router A listens on its veth address only: B, in the other namespace, reaches it over the veth pair
    ensure_certs(certs, hosts=[netns.host_ip])
    router_a = start_secure_router(certs, host=netns.host_ip)
    port_b = free_port()
    env_b = router_env(certs, f"tls/127.0.0.1:{port_b}", connect=[router_a.endpoint])
    router_b = subprocess.Popen(_in_ns(netns, sys.executable, "-m", "services.router"), env=env_b, cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def call_through_b(identity: str, tries: int) -> list[str]:
        r = subprocess.run(_in_ns(netns, sys.executable, "-c", CLIENT, str(certs), identity, f"tls/127.0.0.1:{port_b}",
                                  skills.STATUS.key(), str(tries)), env=env, cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        return list(json.loads(r.stdout))

    try:
        with open_as(certs, "skills", router_a.endpoint) as the_skills:
            served: list[str] = []

            def on_query(q: zenoh.Query) -> None:
                served.append(str(q.key_expr))
                q.reply(q.key_expr, b'{"from": "skills"}')

            _q = the_skills.declare_queryable("lab/skills/rpc/**", on_query)
            got = call_through_b("executive", tries=20)
            if got != ['{"from": "skills"}']:
                stop_process(router_b)
                router_a.stop()
                raise AssertionError(f"{got}\nrouter B:\n{_output(router_b)}\nrouter A:\n{router_a.output()}")
            n = len(served)
            assert call_through_b("viewer", tries=1) == []
            assert call_through_b("operator", tries=1) == []
            assert len(served) == n, f"the skills saw {served[n:]}"
            assert router_b.poll() is None, _output(router_b)
    finally:
        stop_process(router_b)
        router_a.stop()
