"""Test helpers for deploy/'s TLS, authentication and access-control configuration:
certificates made with openssl, and deploy/zenoh-router.json5 / zenoh-client.json5
rewritten with a test's paths, users, address and port (tests/test_acl.py on
loopback, tests/test_hosts.py across emulated hosts)."""

from __future__ import annotations

import ipaddress
import shutil
import subprocess
from pathlib import Path

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
USERS = {"ingest": "i-secret", "tracker": "t-secret", "merger": "m-secret",
         "viewer": "v-secret"}


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def make_certs(d: Path, names: tuple[str, ...] = ("localhost", "127.0.0.1")) -> None:
    """A CA (``ca.pem``) and a router certificate for ``names`` (DNS names and IP
    addresses; ``router-key.pem``, ``router-cert.pem``) in ``d``, by openssl."""
    assert shutil.which("openssl"), "openssl is needed to make the test's certificates"

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca-key.pem", "-out",
        "ca.pem", "-days", "2", "-subj", "/CN=crowdtrack-test-ca")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "router-key.pem", "-out",
        "router.csr", "-subj", f"/CN={names[0]}")
    san = ",".join(f"IP:{n}" if _is_ip(n) else f"DNS:{n}" for n in names)
    (d / "ext.cnf").write_text(f"subjectAltName={san}\n")
    run("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
        "-CAcreateserial", "-out", "router-cert.pem", "-days", "2", "-extfile", "ext.cnf")


def router_config(d: Path, listen: str) -> Path:
    """deploy/zenoh-router.json5 with the certificates and users of ``d``, listening on
    ``listen`` (``tls/ADDRESS:PORT``)."""
    text = (DEPLOY / "zenoh-router.json5").read_text()
    for old, new in (("/etc/crowdtrack/tls/router-key.pem", d / "router-key.pem"),
                     ("/etc/crowdtrack/tls/router-cert.pem", d / "router-cert.pem"),
                     ("/etc/crowdtrack/tls/ca.pem", d / "ca.pem"),
                     ("/etc/crowdtrack/users.txt", d / "users.txt"),
                     ("tls/0.0.0.0:7447", listen)):
        assert old in text, f"deploy/zenoh-router.json5 no longer has {old}"
        text = text.replace(old, str(new))
    (d / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    out = d / "router.json5"
    out.write_text(text)
    return out


def client_config(d: Path, host: str, port: int, user: str | None,
                  password: str | None = None, tls: bool = True,
                  shared_memory: bool = True) -> Path:
    """deploy/zenoh-client.json5 for ``user`` (None: no credentials) connecting to
    ``host:port`` (``tls`` False: a plain TCP endpoint; ``shared_memory`` False: zenoh's
    shared-memory transport off, as between real hosts)."""
    text = (DEPLOY / "zenoh-client.json5").read_text()
    endpoint = f"tls/{host}:{port}" if tls else f"tcp/{host}:{port}"
    text = text.replace("tls/router.example:7447", endpoint)
    text = text.replace("/etc/crowdtrack/tls/ca.pem", str(d / "ca.pem"))
    auth = '    auth: { usrpwd: { user: "tracker", password: "change-me" } },\n'
    assert auth in text, "deploy/zenoh-client.json5 changed its auth line"
    text = text.replace(auth, "" if user is None else
                        f'    auth: {{ usrpwd: {{ user: "{user}", password: '
                        f'"{password or USERS[user]}" }} }},\n')
    if not shared_memory:
        assert "  transport: {\n" in text, "deploy/zenoh-client.json5 changed its transport"
        text = text.replace("  transport: {\n",
                            "  transport: {\n    shared_memory: { enabled: false },\n")
    out = d / f"client-{user}-{password or 'ok'}-{'tls' if tls else 'tcp'}.json5"
    out.write_text(text)
    return out

