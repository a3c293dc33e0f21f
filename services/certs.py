"""Certificates for the bus: a local CA and one certificate per identity, for mutual TLS.

    python -m services.certs                      # create what is missing in ./certs
    python -m services.certs --dir /etc/autochem/certs --host lab-pc.local --host 192.168.1.20
    python -m services.certs --identity viewer2   # one more identity (its ACL role: see services/router/acl.py)

Each identity's certificate has the identity as its common name: the router's access control
(``services.router.acl``) knows a process by that name. Files, in the folder: ``ca.pem`` and
``ca.key`` (the CA), ``<identity>.pem`` and ``<identity>.key``, and ``<identity>.json5`` for the
client identities (a config the zenoh command-line tool reads with ``--config``). Existing files
are kept: with your own CA, put its ``ca.pem`` and ``ca.key`` there first (or your CA's
``ca.pem`` and certificates it issued, named as above). The launcher calls ``ensure_certs`` on
every start, so a first ``python -m services up`` creates them.
"""

from __future__ import annotations

import argparse
import datetime
import fcntl
import ipaddress
import json
import os
import pathlib
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from schemas.keys import SERVICES
from services.runtime.config import LOCAL_CERTS_DIR
from services.runtime.usage import epilog

DEFAULT_DIR = LOCAL_CERTS_DIR
# the services' own identities, the command-line operator (the CLI, the zenoh tool) and a read-only viewer
CLIENT_IDENTITIES: tuple[str, ...] = ("operator", "viewer")
IDENTITIES: tuple[str, ...] = SERVICES + tuple(i for i in CLIENT_IDENTITIES if i not in SERVICES)
"""Every identity once: the viewer is also a service (its liveliness token and health are its own)."""
# names a client may use to reach the router: compose's service name and this machine
ROUTER_HOSTS: tuple[str, ...] = ("router", "localhost", "127.0.0.1")
VALID_DAYS = 825


class CertError(ValueError):
    """The certificates folder cannot be completed; the message says which file and why."""


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write(path: pathlib.Path, data: bytes, private: bool = False) -> None:
    """Write through a temporary file and rename, so that a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    if private:
        tmp.chmod(0o600)
    tmp.replace(path)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


@contextmanager
def _locked(folder: pathlib.Path) -> Iterator[None]:
    """One writer at a time (two launchers starting at once must not make two CAs)."""
    with open(folder / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _load_or_create_ca(folder: pathlib.Path, now: datetime.datetime
                       ) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey | None]:
    ca_pem, ca_key = folder / "ca.pem", folder / "ca.key"
    if ca_pem.is_file():
        ca = x509.load_pem_x509_certificate(ca_pem.read_bytes())
        if not ca_key.is_file():
            return ca, None
        key = serialization.load_pem_private_key(ca_key.read_bytes(), password=None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise CertError(f"{ca_key}: this tool signs with an EC key; issue the certificates with your own CA's tools")
        return ca, key
    key = ec.generate_private_key(ec.SECP256R1())
    ca = (x509.CertificateBuilder().subject_name(_name("autochem local CA")).issuer_name(_name("autochem local CA"))
          .public_key(key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
          .sign(key, hashes.SHA256()))
    _write(ca_key, _key_pem(key), private=True)
    _write(ca_pem, ca.public_bytes(serialization.Encoding.PEM))
    return ca, key


def _issue(ca: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey, identity: str, hosts: Sequence[str],
           now: datetime.datetime) -> tuple[bytes, bytes]:
    """(certificate PEM, key PEM) for ``identity``: its common name, the ``hosts`` as subject
    alternative names (a TLS client checks the server's name against them), client and server use."""
    key = ec.generate_private_key(ec.SECP256R1())
    names = list(dict.fromkeys([identity, *hosts]))
    cert = (x509.CertificateBuilder().subject_name(_name(identity)).issuer_name(ca.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName([_san(h) for h in names]), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return cert.public_bytes(serialization.Encoding.PEM), _key_pem(key)


def client_config(folder: pathlib.Path, identity: str) -> dict[str, object]:
    """A Zenoh client config that presents ``identity`` over mutual TLS (the endpoint is given apart)."""
    d = folder.resolve()
    return {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": {
            "root_ca_certificate": str(d / "ca.pem"),
            "connect_certificate": str(d / f"{identity}.pem"),
            "connect_private_key": str(d / f"{identity}.key"),
            "enable_mtls": True,
            "verify_name_on_connect": True,
        }}},
    }


def ensure_certs(folder: pathlib.Path, identities: Sequence[str] = IDENTITIES, hosts: Sequence[str] = (),
                 router_names: Sequence[str] = ("router",)) -> list[str]:
    """Create in ``folder`` the CA and each identity's certificate that is missing, and the client
    configs; returns the identities it issued. ``hosts``: more names or addresses of the router
    (``router_names``: the identities that listen) for its certificate. Raises CertError when a
    certificate is missing and the CA's key is not there to issue it."""
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    issued: list[str] = []
    with _locked(folder):
        ca, ca_key = _load_or_create_ca(folder, now)
        for ident in identities:
            cert, key = folder / f"{ident}.pem", folder / f"{ident}.key"
            if cert.is_file() and key.is_file():
                continue
            if ca_key is None:
                raise CertError(f"{folder}: no {cert.name} for identity {ident!r}, and no ca.key to issue it "
                                "(put the certificate your CA issued there, or the CA's key)")
            names = [*ROUTER_HOSTS, *hosts] if ident in router_names else []
            cert_pem, key_pem = _issue(ca, ca_key, ident, names, now)
            _write(key, key_pem, private=True)
            _write(cert, cert_pem)
            issued.append(ident)
        for ident in CLIENT_IDENTITIES:
            if ident in identities:
                _write(folder / f"{ident}.json5", (json.dumps(client_config(folder, ident), indent=2) + "\n").encode())
    return issued


def common_name(cert_pem: pathlib.Path) -> str:
    """The common name of a certificate file."""
    cert = x509.load_pem_x509_certificate(cert_pem.read_bytes())
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def main(argv: list[str] | None = None) -> int:
    """``python -m services.certs [--dir D] [--identity N]... [--host H]...``: 0 done, 1 cannot, 2 bad usage."""
    ap = argparse.ArgumentParser(prog="python -m services.certs",
                                 description="create a local CA and a certificate per bus identity (mutual TLS)",
                                 epilog=epilog(exit_codes=((0, "done (or nothing was missing)"),
                                                           (1, "a file cannot be written or read"), (2, "bad usage")),
                                               bus=False), formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dir", type=pathlib.Path, default=DEFAULT_DIR, help=f"the folder (default {DEFAULT_DIR})")
    ap.add_argument("--identity", action="append", default=[],
                    help="one more identity besides the built-in ones (repeatable)")
    ap.add_argument("--host", action="append", default=[],
                    help="one more name or address clients use to reach the router (repeatable; "
                         "for a router certificate created by this run)")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exit_:  # --help or a usage error: an exit code, so that a wrapping CLI can return it
        return exit_.code if isinstance(exit_.code, int) else 2
    bad = [i for i in args.identity if not i.replace("_", "").replace("-", "").isalnum()]
    if bad:
        print(f"certs: identity {bad[0]!r} must be letters, digits, - and _", file=sys.stderr)
        return 2
    try:
        issued = ensure_certs(args.dir, IDENTITIES + tuple(args.identity), args.host)
    except (CertError, OSError, ValueError) as exc:
        print(f"certs: {exc}", file=sys.stderr)
        return 1
    print(f"certs: {args.dir}: issued {', '.join(issued) if issued else 'nothing (all present)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
