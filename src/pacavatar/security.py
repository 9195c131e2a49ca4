"""Certificates for Zenoh mutual TLS: one CA, a robot certificate and an operator certificate.

::

    paths = make_certificates("certs/", hosts=("robot.example.org", "10.0.0.7"))
    # certs/ca.pem, certs/ca.key (keep offline), certs/robot.pem + robot.key, operator.pem + operator.key

Both leaf certificates are valid as TLS server *and* client (either program may listen), carry the
given host names and IP addresses as subject alternative names (Zenoh checks the name it dialled
when ``verify_name_on_connect`` is on), and are signed by the CA; each side trusts only that CA, so
a peer without a certificate from it cannot open a link. Keys are ECDSA P-256, written with mode
0600. ``write_credentials`` writes the ``user:password`` dictionary of Zenoh's usrpwd
authentication (also 0600).
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CertPaths", "make_certificates", "write_credentials", "ROLES"]

ROLES = ("robot", "operator")


@dataclass(frozen=True, slots=True)
class CertPaths:
    ca_cert: Path
    ca_key: Path
    certs: dict[str, tuple[Path, Path]]  # role -> (certificate, private key)


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _san(hosts: tuple[str, ...]):
    from cryptography import x509

    names: list = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def make_certificates(
    out_dir: str | Path,
    hosts: tuple[str, ...] = ("localhost", "127.0.0.1"),
    valid_days: int = 365,
    avatar_id: str = "avatar",
) -> CertPaths:
    """Create the CA and the robot/operator certificates in ``out_dir`` (made if missing)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    now = _dt.datetime.now(_dt.timezone.utc)
    start = now - _dt.timedelta(minutes=5)
    end = now + _dt.timedelta(days=valid_days)

    def pem_key(k) -> bytes:
        return k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"pacavatar CA ({avatar_id})")])
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    ca_cert_path, ca_key_path = out / "ca.pem", out / "ca.key"
    ca_cert_path.write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    _write_private(ca_key_path, pem_key(ca_key))
    certs: dict[str, tuple[Path, Path]] = {}
    for role in ROLES:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"pacavatar {role} ({avatar_id})")]))
            .issuer_name(ca_name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(True, False, False, False, False, False, False, False, False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
            .add_extension(_san(tuple(hosts)), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        cp, kp = out / f"{role}.pem", out / f"{role}.key"
        cp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _write_private(kp, pem_key(key))
        certs[role] = (cp, kp)
    return CertPaths(ca_cert=ca_cert_path, ca_key=ca_key_path, certs=certs)


def write_credentials(path: str | Path, users: dict[str, str] | None = None) -> dict[str, str]:
    """Write a Zenoh usrpwd dictionary (``user:password`` lines, mode 0600); returns it.

    Without ``users``, makes one random 128-bit password each for ``robot`` and ``operator``.
    """
    users = users if users is not None else {role: secrets.token_urlsafe(16) for role in ROLES}
    for u, p in users.items():
        if ":" in u or "\n" in u or "\n" in p:
            raise ValueError("user names may not contain ':' or newlines; passwords no newlines")
    _write_private(Path(path), "".join(f"{u}:{p}\n" for u, p in users.items()).encode())
    return users
