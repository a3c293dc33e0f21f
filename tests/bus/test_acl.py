"""The bus's access control, enforced by Zenoh on a router with mutual TLS (services/router/acl.py).

One router on a random loopback port and small sessions, each presenting one identity: for each rule,
a client without credentials or with the wrong identity is refused, and the allowed one passes.
A refused put is shown missing by a later put from the same session that is allowed and heard:
messages from one session reach a subscriber in order, so once the later one arrived, the refused
one would have too.
"""

from __future__ import annotations

import datetime
import json
import pathlib
import threading
from collections.abc import Iterator

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from schemas import executive, sim, skills
from schemas.keys import HEARTBEAT_CMD
from schemas.table import ROUTES
from services.certs import IDENTITIES, common_name, ensure_certs
from services.router.acl import acl_config, callers
from services.runtime.config import BusConfig, ConfigError, TlsIdentity, zenoh_config
from tests.secure_bus import SecureRouter, open_as, start_secure_router
from tests.waits import wait_until

QUERY_TIMEOUT_S = 1.5  # a refused query is dropped by the router: the caller hears nothing until then


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    d = tmp_path_factory.mktemp("certs")
    ensure_certs(d)
    return d


@pytest.fixture(scope="module")
def router(certs: pathlib.Path) -> Iterator[SecureRouter]:
    r = start_secure_router(certs)
    yield r
    r.stop()


class Heard:
    """What one session's subscriptions received, in order, with a wait for a key."""

    def __init__(self, session: zenoh.Session, keys: list[str]) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self._cond = threading.Condition()
        self._subs = [session.declare_subscriber(k, self._on) for k in keys]

    def _on(self, s: zenoh.Sample) -> None:
        with self._cond:
            self.samples.append((str(s.key_expr), s.payload.to_bytes()))
            self._cond.notify_all()

    def payloads(self, key: str) -> list[bytes]:
        with self._cond:
            return [p for k, p in self.samples if k == key]


def _say(session: zenoh.Session, text: str) -> None:
    """A put every identity may make (the heartbeat's demo command): the marker after a refused put."""
    session.put(HEARTBEAT_CMD.key(), json.dumps({"text": text}))


def _heard_marker(heard: Heard, session: zenoh.Session, text: str) -> None:
    """Put the marker from ``session`` until ``heard`` has it (the first may precede the subscription's
    arrival at the router)."""
    def got() -> bool:
        if any(json.loads(p).get("text") == text for p in heard.payloads(HEARTBEAT_CMD.key())):
            return True
        _say(session, text)
        return False
    wait_until(got, 10.0, f"the marker {text!r}", poll_s=0.05)


def _answers(client: zenoh.Session, key: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in client.get(key, payload=b"{}", timeout=QUERY_TIMEOUT_S)
            if r.ok is not None]


def _serve(session: zenoh.Session, key: str, answer: bytes, log: list[str]) -> zenoh.Queryable[None]:
    def on_query(q: zenoh.Query) -> None:
        log.append(str(q.key_expr))
        q.reply(q.key_expr, answer)
    return session.declare_queryable(key, on_query)


def _answers_until(session: zenoh.Session, key: str, answer: bytes) -> list[bytes]:
    """Query until ``answer`` comes back (a queryable just declared may not be routed yet)."""
    got: list[bytes] = []

    def ok() -> bool:
        got[:] = _answers(session, key)
        return answer in got
    wait_until(ok, 15.0, f"{answer!r} on {key}", poll_s=0.0)
    return got


# -- who may connect -------------------------------------------------------------------------------


def _foreign_ca_cert(tmp: pathlib.Path, cn: str) -> pathlib.Path:
    """A folder with the bus's CA as ``ca.pem`` but a certificate for ``cn`` signed by another CA."""
    now = datetime.datetime.now(datetime.UTC)
    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "someone else's CA")])
    cert = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)]))
            .issuer_name(name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
            .sign(ca_key, hashes.SHA256()))
    (tmp / f"{cn}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    (tmp / f"{cn}.key").write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                      serialization.NoEncryption()))
    return tmp


def test_a_client_without_a_certificate_of_the_bus_ca_cannot_connect(
        router: SecureRouter, certs: pathlib.Path, tmp_path: pathlib.Path) -> None:
    plain = zenoh_config(BusConfig(service="anon", endpoint=f"tcp/127.0.0.1:{router.port}"))
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain)
    no_cert = zenoh_config(BusConfig(service="anon", endpoint=router.endpoint))
    no_cert.insert_json5("transport/link/tls", json.dumps({"root_ca_certificate": str(certs / "ca.pem")}))
    with pytest.raises(zenoh.ZError):
        zenoh.open(no_cert)
    foreign = _foreign_ca_cert(tmp_path, "skills")
    (foreign / "ca.pem").write_bytes((certs / "ca.pem").read_bytes())
    with pytest.raises(zenoh.ZError):
        open_as(foreign, "skills", router.endpoint)
    with open_as(certs, "skills", router.endpoint) as s:  # the same name, from the bus's CA
        assert str(s.zid())


def test_each_certificate_names_its_identity(certs: pathlib.Path) -> None:
    assert {common_name(certs / f"{i}.pem") for i in IDENTITIES} == set(IDENTITIES)
    with pytest.raises(ConfigError, match="no nobody.pem"):
        TlsIdentity("nobody", certs).check()
    with pytest.raises(ConfigError, match="must be tls/"):
        BusConfig(service="sim", endpoint="tcp/127.0.0.1:7447", tls=TlsIdentity("sim", certs))


# -- the sim's commands: the skills service only ---------------------------------------------------


def test_only_the_skills_service_commands_the_sims_arm(router: SecureRouter, certs: pathlib.Path) -> None:
    wrist, gripper = sim.WRIST_VELOCITY.key(), sim.GRIPPER.key()
    with open_as(certs, "sim", router.endpoint) as the_sim:
        heard = Heard(the_sim, [wrist, HEARTBEAT_CMD.key()])
        served: list[str] = []
        _q = _serve(the_sim, "lab/sim/rpc/**", b'{"from": "sim"}', served)
        for intruder in ("executive", "operator", "viewer", "perception"):
            with open_as(certs, intruder, router.endpoint) as s:
                s.put(wrist, b'{"intruder": "%s"}' % intruder.encode())
                _heard_marker(heard, s, f"after {intruder}")
                assert _answers(s, gripper) == [], f"{intruder} reached sim/rpc/gripper"
        assert heard.payloads(wrist) == [] and served == []
        with open_as(certs, "skills", router.endpoint) as s:
            s.put(wrist, b'{"from": "skills"}')
            _heard_marker(heard, s, "after skills")
            assert heard.payloads(wrist) == [b'{"from": "skills"}']
            assert _answers_until(s, gripper, b'{"from": "sim"}') == [b'{"from": "sim"}']
        assert served == [gripper]


# -- the skills: the executive only; the executive's run and cancel: the operator --------------------


@pytest.mark.parametrize(("owner", "key", "allowed", "refused"), [
    ("skills", skills.EXECUTE.key(), "executive", ("operator", "viewer", "sim", "planner")),
    ("executive", executive.RUN.key(), "operator", ("viewer", "skills", "sim", "recorder")),
    ("executive", executive.CANCEL.key(), "operator", ("viewer", "llm")),
])
def test_an_rpc_answers_only_its_callers(router: SecureRouter, certs: pathlib.Path, owner: str, key: str,
                                         allowed: str, refused: tuple[str, ...]) -> None:
    answer = json.dumps({"from": owner}).encode()
    with open_as(certs, owner, router.endpoint) as service:
        served: list[str] = []
        _q = _serve(service, f"lab/{owner}/rpc/**", answer, served)
        with open_as(certs, allowed, router.endpoint) as s:
            assert _answers_until(s, key, answer) == [answer]
        n = len(served)
        for intruder in refused:
            with open_as(certs, intruder, router.endpoint) as s:
                assert _answers(s, key) == [], f"{intruder} called {key}"
        assert len(served) == n, f"the service saw {served[n:]}"


# -- a queryable, a publication and a liveliness token belong to their service ----------------------


def test_no_other_identity_answers_a_services_queryable(router: SecureRouter, certs: pathlib.Path) -> None:
    key = skills.STATUS.key()
    with open_as(certs, "executive", router.endpoint) as caller:
        for rogue in ("viewer", "operator", "planner", "sim"):
            with open_as(certs, rogue, router.endpoint) as s:
                _forged = (_serve(s, "lab/skills/rpc/**", b'{"forged": true}', []),  # the service's own and the
                       _serve(s, key, b'{"forged": true}', []))  # exact key: neither is declared
                _heard_marker(Heard(caller, [HEARTBEAT_CMD.key()]), s, f"{rogue} declared")
                assert _answers(caller, key) == [], f"{rogue} answered {key}"
        with open_as(certs, "skills", router.endpoint) as s:
            _genuine = _serve(s, "lab/skills/rpc/**", b'{"genuine": true}', [])
            assert _answers_until(caller, key, b'{"genuine": true}') == [b'{"genuine": true}']


def test_only_the_owner_publishes_its_state(router: SecureRouter, certs: pathlib.Path) -> None:
    joints = sim.JOINTS.key()
    with open_as(certs, "skills", router.endpoint) as reader:
        heard = Heard(reader, [joints, HEARTBEAT_CMD.key()])
        for rogue in ("skills", "executive", "viewer"):
            with open_as(certs, rogue, router.endpoint) as s:
                s.put(joints, b'{"forged": true}')
                _heard_marker(heard, s, f"after {rogue}")
        assert heard.payloads(joints) == []
        with open_as(certs, "sim", router.endpoint) as s:
            s.put(joints, b'{"genuine": true}')
            _heard_marker(heard, s, "after sim")
        assert heard.payloads(joints) == [b'{"genuine": true}']


def _alive(client: zenoh.Session) -> list[str]:
    return sorted(str(r.ok.key_expr) for r in client.liveliness().get("lab/*/alive", timeout=1.0) if r.ok is not None)


def test_no_other_identity_declares_a_services_liveliness(router: SecureRouter, certs: pathlib.Path) -> None:
    with open_as(certs, "operator", router.endpoint) as ps:
        watch = Heard(ps, [HEARTBEAT_CMD.key()])
        for rogue in ("viewer", "operator", "skills"):
            with open_as(certs, rogue, router.endpoint) as s:
                _t = s.liveliness().declare_token("lab/sim/alive")
                # the operator is no service: no token of its own either (the viewer, a service, has one)
                _t2 = s.liveliness().declare_token(f"lab/{rogue}/alive") if rogue == "operator" else None
                _heard_marker(watch, s, f"{rogue} declared")
                assert _alive(ps) == [], f"{rogue}'s token is listed"
        with open_as(certs, "sim", router.endpoint) as s:
            _t = s.liveliness().declare_token("lab/sim/alive")
            assert wait_until(lambda: _alive(ps), 10.0, "the sim's token") == ["lab/sim/alive"]


# -- the rules themselves --------------------------------------------------------------------------


def test_the_rules_follow_the_key_table() -> None:
    by_rel = {r.rel: r for r in ROUTES}
    arm = [r for r in ROUTES if r.service == "sim" and r.kind in ("rpc", "cmd") and r.name != "ping"
           and r.rel not in ("sim/rpc/capture", "sim/rpc/manifest", "sim/rpc/reset", "sim/rpc/poses")]
    assert {"sim/cmd/wrist_velocity", "sim/rpc/gripper", "sim/rpc/tool", "sim/rpc/trajectory"} <= {r.rel for r in arm}
    assert all(callers(r) == {"sim", "skills"} for r in arm)
    assert all(callers(r) == {"skills", "executive"} for r in ROUTES
               if r.service == "skills" and r.kind == "rpc" and r.name != "ping")
    assert callers(by_rel["executive/rpc/run"]) == callers(by_rel["executive/rpc/cancel"]) == {"executive", "operator"}
    acl = acl_config()
    assert acl["default_permission"] == "deny"
    assert {s["id"] for s in acl["subjects"]} == set(IDENTITIES)
    rules = {r["id"]: r for r in acl["rules"]}
    viewer = next(p for p in acl["policies"] if p["id"] == "viewer")
    # the viewer reads, pings and says (the demo service); as a service it declares its own token,
    # publishes its own state and answers its own ping, and nothing else
    assert sorted(rules[r]["messages"][0] for r in viewer["rules"]) == [
        "declare_queryable", "liveliness_token", "put", "put", "query"]
    for r in viewer["rules"]:
        if r in ("viewer-alive", "viewer-publish", "viewer-serve"):
            assert all(k.startswith("lab/viewer/") for k in rules[r]["key_exprs"]), rules[r]
    assert set(rules["viewer-query"]["key_exprs"]) == {"lab/*/rpc/ping", "lab/heartbeat/rpc/echo"} | {
        r.key() for r in ROUTES if r.name == "ping"}
