"""Throwaway certificates for the TLS tests, Zenoh configurations made from deploy/, and a
TLS lab on loopback (``Lab``) that the security tests share.

The certificates are what ``deploy/make-lab-certs.sh`` makes (an EC P-256 CA, host
certificates with the host's CN, a subjectAltName and both TLS usages), written in the same
layout (``DIR/{ca.pem,host.pem,host.key}`` per host), so that the deploy files can be used
with nothing changed but their paths, endpoints and namespace (``deploy_config``).
"""

from __future__ import annotations

import datetime
import ipaddress
import re
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from helpers import wait_for

from swarm_agent.transport import use_small_runtime

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
DEPLOY_TLS_DIR = "/etc/swarm-search/tls"
DEPLOY_NAMESPACE = "lab"  # the namespace the shipped router file grants (make-router-config.py)
VALID = datetime.timedelta(days=1)
ARRIVE_S = 10.0
GRACE_S = 0.5


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


@dataclass
class CertificateAuthority:
    """A CA made on the spot; ``host`` writes a certificate it signs in the deploy layout."""

    name: str
    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @classmethod
    def create(cls, name: str = "test lab CA") -> CertificateAuthority:
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.UTC)
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(name))
            .issuer_name(_name(name))
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + VALID)
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=False,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    key_cert_sign=True,
                    crl_sign=True,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
            .sign(key, hashes.SHA256())
        )
        return cls(name, key, cert)

    def host(
        self,
        directory: Path,
        common_name: str,
        *,
        dns_names: tuple[str, ...] = (),
        ip_addresses: tuple[str, ...] = (),
    ) -> Path:
        """Write ``directory/{ca.pem,host.pem,host.key}`` for a host named ``common_name``."""
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.UTC)
        names: list[x509.GeneralName] = [x509.DNSName(n) for n in dns_names or (common_name,)]
        names += [x509.IPAddress(ipaddress.ip_address(a)) for a in ip_addresses]
        usages = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(common_name))
            .issuer_name(self.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + VALID)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()), False
            )
            .sign(self.key, hashes.SHA256())
        )
        directory.mkdir(parents=True, exist_ok=True)
        (directory / "ca.pem").write_bytes(_pem(self.cert))
        (directory / "host.pem").write_bytes(_pem(cert))
        (directory / "host.key").write_bytes(_key_pem(key))
        return directory


def deploy_config(
    name: str | Path, out: Path, *, tls_dir: Path, endpoint: str, namespace: str | None = None
) -> Path:
    """``deploy/NAME`` (or the file ``name``) with its TLS files in ``tls_dir``, its one
    endpoint replaced and, for the router, its rules moved to ``namespace``.

    Only what a lab sets changes: the certificate folder, the host of ``tls/HOST:7447``
    (``ROUTER_HOST`` in the client, ``LAB_ADDRESS`` in the router; ``endpoint`` is
    ``HOST:PORT``), and the namespace ``lab`` of every key in the router's rules, which the
    lab would regenerate with ``make-router-config.py --namespace``. Every other setting,
    the access rules above all, is the file's.
    """
    text = (name if isinstance(name, Path) else DEPLOY / name).read_text()
    text, endpoints = re.subn(r"tls/[A-Za-z0-9_.:\[\]-]+:7447", f"tls/{endpoint}", text)
    assert endpoints, f"{name} has no tls/HOST:7447 endpoint"
    assert DEPLOY_TLS_DIR in text, f"{name} does not use {DEPLOY_TLS_DIR}"
    text = text.replace(DEPLOY_TLS_DIR, str(tls_dir))
    if namespace is not None:
        granted = f'"swarm/{DEPLOY_NAMESPACE}/'
        assert granted in text, f"{name} grants nothing in the namespace {DEPLOY_NAMESPACE}"
        text = text.replace(granted, f'"swarm/{namespace}/')
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out


class Heard:
    """Everything a subscriber got: (key, payload), in arrival order."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def topics(self) -> set[str]:
        with self.lock:
            return {key for key, _ in self.items}

    def payloads(self, key: str) -> list[bytes]:
        with self.lock:
            return [payload for k, payload in self.items if k == key]

    def wait_for(self, key: str, payload: bytes | None = None, timeout: float = ARRIVE_S) -> bool:
        def arrived() -> bool:
            return key in self.topics() and (payload is None or payload in self.payloads(key))

        return bool(wait_for(arrived, timeout))


def subscribe(session: zenoh.Session, key: str) -> Heard:
    heard = Heard()
    session.declare_subscriber(key, heard)
    return heard


def until_heard(heard: Heard, send: Callable[[], None], key: str) -> bool:
    """Send again and again until ``heard`` has ``key``: subscriptions take a moment to
    reach the router, and a put before that goes nowhere."""
    deadline = time.monotonic() + ARRIVE_S
    while time.monotonic() < deadline:
        send()
        if heard.wait_for(key, timeout=0.1):
            return True
    return False


@dataclass
class Lab:
    """A lab CA, the TLS router with the deploy ACL, and certified hosts on loopback.

    The router's rules are the shipped file's, moved to ``namespace`` (one per test, so that
    tests never hear each other); every other namespace is closed to every certificate.
    """

    directory: Path
    port: int
    namespace: str
    ca: CertificateAuthority
    router: zenoh.Session
    sessions: list[zenoh.Session] = field(default_factory=list)

    @classmethod
    def start(cls, directory: Path, port: int, namespace: str) -> Lab:
        """Make a CA, and start the router of ``deploy/zenoh-tls-router.json5`` in this
        process on ``127.0.0.1:port`` (a router session's own puts bypass the rules, so
        tests publish from client sessions only)."""
        use_small_runtime()
        ca = CertificateAuthority.create()
        router_dir = ca.host(
            directory / "router", "router", dns_names=("localhost",), ip_addresses=("127.0.0.1",)
        )
        router_file = deploy_config(
            "zenoh-tls-router.json5",
            router_dir / "zenoh.json5",
            tls_dir=router_dir,
            endpoint=f"127.0.0.1:{port}",
            namespace=namespace,
        )
        router = zenoh.open(zenoh.Config.from_file(str(router_file)))
        return cls(directory, port, namespace, ca, router)

    @property
    def endpoint(self) -> str:
        return f"localhost:{self.port}"

    def certificate(self, name: str, *, ca: CertificateAuthority | None = None) -> Path:
        """A host folder with ``name``'s certificate, signed by ``ca`` (default: the lab's)."""
        folder = self.directory / (name if ca is None else f"{name}-{ca.name.replace(' ', '-')}")
        if not (folder / "host.pem").exists():
            (ca or self.ca).host(folder, name)
            if ca is not None:  # an outsider still trusts the lab's CA for the router
                shutil.copy(self.directory / "router" / "ca.pem", folder / "ca.pem")
        return folder

    def client_file(self, name: str, *, ca: CertificateAuthority | None = None) -> Path:
        """``deploy/zenoh-tls-client.json5`` for the host ``name``."""
        folder = self.certificate(name, ca=ca)
        return deploy_config(
            "zenoh-tls-client.json5", folder / "zenoh.json5", tls_dir=folder, endpoint=self.endpoint
        )

    def client_config(self, name: str, *, ca: CertificateAuthority | None = None) -> zenoh.Config:
        conf = zenoh.Config.from_file(str(self.client_file(name, ca=ca)))
        conf.insert_json5("connect/timeout_ms", "2000")  # fail fast, not in the lab's 10 s
        return conf

    def open(self, name: str) -> zenoh.Session:
        session = zenoh.open(self.client_config(name))
        self.sessions.append(session)
        return session

    def close(self) -> None:
        for session in [*self.sessions, self.router]:
            session.close()
