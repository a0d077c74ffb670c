"""Throwaway certificates for the TLS tests, and Zenoh configurations made from deploy/.

The certificates are what ``deploy/make-lab-certs.sh`` makes (an EC P-256 CA, host
certificates with the host's CN, a subjectAltName and both TLS usages), written in the same
layout (``DIR/{ca.pem,host.pem,host.key}`` per host), so that the deploy files can be used
with nothing changed but their paths and endpoints (``deploy_config``).
"""

from __future__ import annotations

import datetime
import ipaddress
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
DEPLOY_TLS_DIR = "/etc/swarm-search/tls"
VALID = datetime.timedelta(days=1)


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


def deploy_config(name: str, out: Path, *, tls_dir: Path, endpoint: str) -> Path:
    """``deploy/NAME`` with its TLS files in ``tls_dir`` and its one endpoint replaced.

    Only the lines a lab edits change: the certificate folder, ``ROUTER_HOST:7447`` in the
    client and ``0.0.0.0:7447`` in the router (``endpoint`` is ``HOST:PORT``). Every other
    setting, the access rules above all, is the shipped file's.
    """
    text = (DEPLOY / name).read_text()
    for placeholder in ("ROUTER_HOST:7447", "0.0.0.0:7447"):
        text = text.replace(f"tls/{placeholder}", f"tls/{endpoint}")
    assert DEPLOY_TLS_DIR in text, f"{name} does not use {DEPLOY_TLS_DIR}"
    text = text.replace(DEPLOY_TLS_DIR, str(tls_dir))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out
