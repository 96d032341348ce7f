"""Certificates for mutual TLS: a private root CA, one issuer and one certificate per process.

Pure crypto with the `cryptography` library; no files, no zenoh. Keys are
ECDSA P-256 (PKCS#8 PEM), which zenoh's rustls accepts.

Why an issuer per process: zenoh's TLS checks a peer's chain against its
trust anchors and has no certificate revocation list. So nobody trusts the
root: the router trusts one small issuing CA per process (signed by the
root, allowed to sign one end certificate, its key thrown away once it
has), and the clients trust the router's own issuer. Leaving a process's
issuer out of the router's anchors refuses that process, and that process
alone; rotating a process (or the router) gives it a new issuer, which
leaves its old certificate with nothing to chain to. Not even the root's
key can then make a certificate that anyone accepts without a new config.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROOT_DAYS = 3650          # the root outlives many rotations of the processes' certificates
CLOCK_SKEW = dt.timedelta(minutes=5)  # valid a little before issue: hosts' clocks differ


@dataclass(frozen=True)
class Issued:
    """A process's credentials, PEM: its key, its certificate, the issuer the router trusts."""

    key: bytes
    cert: bytes
    issuer: bytes


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "swarm"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def cert_pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _builder(subject: str, issuer: x509.Name, public_key: ec.EllipticCurvePublicKey, now: dt.datetime,
             days: float) -> x509.CertificateBuilder:
    return (x509.CertificateBuilder().subject_name(_name(subject)).issuer_name(issuer)
            .public_key(public_key).serial_number(x509.random_serial_number())
            .not_valid_before(now - CLOCK_SKEW).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(public_key), critical=False))


def _ca(builder: x509.CertificateBuilder, path_length: int) -> x509.CertificateBuilder:
    return (builder.add_extension(x509.BasicConstraints(ca=True, path_length=path_length), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True))


def _end(builder: x509.CertificateBuilder, usage: x509.ObjectIdentifier) -> x509.CertificateBuilder:
    return (builder.add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([usage]), critical=False))


@dataclass(frozen=True)
class Authority:
    """The private root CA. Its key signs the issuers, and stays out of every host's bundle."""

    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @classmethod
    def create(cls, name: str = "swarm root CA", now: dt.datetime | None = None) -> Authority:
        now = now or utcnow()
        key = _new_key()
        builder = _ca(_builder(name, _name(name), key.public_key(), now, ROOT_DAYS), path_length=1)
        return cls(key, builder.sign(key, hashes.SHA256()))

    @classmethod
    def from_pem(cls, key: bytes, cert: bytes) -> Authority:
        """The CA from its files; ValueError if they are not a key this module made and a certificate."""
        private = serialization.load_pem_private_key(key, password=None)
        if not isinstance(private, ec.EllipticCurvePrivateKey):
            raise ValueError("the CA's key is not an ECDSA key")
        return cls(private, x509.load_pem_x509_certificate(cert))

    def key_pem(self) -> bytes:
        return key_pem(self.key)

    def cert_pem(self) -> bytes:
        return cert_pem(self.cert)

    def _signed(self, builder: x509.CertificateBuilder) -> x509.Certificate:
        return (builder.add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()),
                                      critical=False).sign(self.key, hashes.SHA256()))

    def _issue(self, common_name: str, usage: x509.ObjectIdentifier, days: float, now: dt.datetime | None,
               san: x509.SubjectAlternativeName | None = None) -> Issued:
        """A key and an end certificate (CN = common_name) under a fresh issuer for it
        alone; the issuer's key is dropped here, so it signs nothing else, ever."""
        now = now or utcnow()
        issuer_key = _new_key()
        issuer = self._signed(_ca(_builder(f"swarm issuer {common_name}", self.cert.subject,
                                           issuer_key.public_key(), now, days), path_length=0))
        key = _new_key()
        builder = (_end(_builder(common_name, issuer.subject, key.public_key(), now, days), usage)
                   .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key()),
                                  critical=False))
        if san is not None:
            builder = builder.add_extension(san, critical=False)
        return Issued(key_pem(key), cert_pem(builder.sign(issuer_key, hashes.SHA256())), cert_pem(issuer))

    def issue_client(self, common_name: str, days: float, now: dt.datetime | None = None) -> Issued:
        """A process's key and client certificate; CN = common_name, its ACL subject."""
        return self._issue(common_name, ExtendedKeyUsageOID.CLIENT_AUTH, days, now)

    def issue_server(self, host: str, days: float, now: dt.datetime | None = None) -> Issued:
        """The router's key and server certificate; its subject-alternative name is the
        host clients connect to (an IP address or a DNS name). Clients trust its issuer,
        not the root, so rotating the router retires its old certificate too."""
        return self._issue("router", ExtendedKeyUsageOID.SERVER_AUTH, days, now,
                           x509.SubjectAlternativeName([host_name(host)]))


def host_name(host: str) -> x509.GeneralName:
    """An IP address SAN for an address, a DNS SAN otherwise."""
    try:
        return x509.IPAddress(ipaddress.ip_address(host.strip("[]")))
    except ValueError:
        return x509.DNSName(host)


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)

