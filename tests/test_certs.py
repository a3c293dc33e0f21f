"""The certificate tool and the router's refusal to run without certificates."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

from cryptography import x509

from services.certs import IDENTITIES, CertError, common_name, ensure_certs, main

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_the_tool_issues_what_is_missing_and_keeps_what_exists(tmp_path: pathlib.Path) -> None:
    assert main(["--help"]) == 0
    d = tmp_path / "certs"
    assert main(["--dir", str(d), "--identity", "viewer2", "--host", "lab-pc.local", "--host", "10.1.2.3"]) == 0
    assert {common_name(d / f"{i}.pem") for i in (*IDENTITIES, "viewer2")} == {*IDENTITIES, "viewer2"}
    router = x509.load_pem_x509_certificate((d / "router.pem").read_bytes())
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"router", "localhost", "lab-pc.local"} <= set(names.get_values_for_type(x509.DNSName))
    assert {str(a) for a in names.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "10.1.2.3"}
    assert oct((d / "ca.key").stat().st_mode & 0o777) == "0o600"
    before = (d / "sim.pem").read_bytes()
    assert ensure_certs(d) == [] and (d / "sim.pem").read_bytes() == before
    (d / "sim.pem").unlink()
    assert ensure_certs(d) == ["sim"]
    assert main(["--dir", str(d), "--identity", "no/slash"]) == 2


def test_without_the_ca_key_a_missing_certificate_is_a_named_error(tmp_path: pathlib.Path) -> None:
    ensure_certs(tmp_path, ("sim",))
    (tmp_path / "ca.key").unlink()
    assert ensure_certs(tmp_path, ("sim",)) == []  # what exists is enough
    try:
        ensure_certs(tmp_path, ("sim", "skills"))
    except CertError as exc:
        assert "skills.pem" in str(exc) and "ca.key" in str(exc)
    else:
        raise AssertionError("no CertError")


def test_the_router_refuses_to_run_open_unless_told(tmp_path: pathlib.Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")}
    r = subprocess.run([sys.executable, "-m", "services.router"], env=env, cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "AUTOCHEM_CERTS_DIR" in r.stderr + r.stdout
    ensure_certs(tmp_path)
    r = subprocess.run([sys.executable, "-m", "services.router"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, env=dict(env, AUTOCHEM_CERTS_DIR=str(tmp_path),
                                            AUTOCHEM_ROUTER_CONNECT="tcp/10.0.0.1:7447"))
    assert r.returncode == 2 and "is not a tls/ endpoint" in r.stderr + r.stdout
