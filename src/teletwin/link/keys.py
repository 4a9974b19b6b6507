"""What a two-machine deployment needs to authenticate: a CA, certificates, passwords.

:func:`write_deployment` writes into one folder::

    ca.pem, ca.key            the deployment's certificate authority (self-signed)
    site.pem, site.key        the site's certificate, signed by the CA
    master.pem, master.key    the master's certificate, signed by the CA
    site.auth                 Zenoh's usrpwd dictionary: one ``user:password`` line per master
    master.auth               the first master's ``user:password`` (what ``--auth`` reads)

Keys are ECDSA P-256 in PKCS#8 PEM (what rustls, under Zenoh's TLS, reads); both leaf
certificates carry serverAuth and clientAuth (Zenoh's TLS is mutual) and name
``localhost``, 127.0.0.1 and ::1. Private keys and the password files are mode 0600.
Passwords come from :mod:`secrets` (the OS's cryptographic generator — a seeded generator
would make them guessable, so none is injected); the validity window starts at ``now``.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from teletwin.errors import LinkError

if TYPE_CHECKING:
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec

__all__ = ["DEPLOYMENT_FILES", "Deployment", "write_deployment"]

DEPLOYMENT_FILES = (
    "ca.pem",
    "ca.key",
    "site.pem",
    "site.key",
    "master.pem",
    "master.key",
    "site.auth",
    "master.auth",
)
"""The files :func:`write_deployment` writes (and, with ``force``, overwrites)."""

_SECRET_MODE = 0o600
_PUBLIC_MODE = 0o644


@dataclass(frozen=True)
class Deployment:
    """Where :func:`write_deployment` put things, and who may connect.

    Attributes:
        directory: the folder written.
        users: the masters' user names in ``site.auth``; ``master.auth`` holds the first.
        not_after: end of the certificates' validity (UTC).
    """

    directory: Path
    users: tuple[str, ...]
    not_after: dt.datetime

    def path(self, name: str) -> Path:
        """One of :data:`DEPLOYMENT_FILES` in :attr:`directory`."""
        if name not in DEPLOYMENT_FILES:
            raise LinkError(f"{name!r} is not a deployment file; valid: {list(DEPLOYMENT_FILES)}")
        return self.directory / name


def write_deployment(
    directory: Path,
    *,
    now: dt.datetime,
    valid_days: int = 365,
    users: Sequence[str] = ("master",),
    force: bool = False,
) -> Deployment:
    """Write a CA, site and master certificates and the usrpwd files into ``directory``.

    Args:
        directory: created if missing (with its parents).
        now: start of the certificates' validity, timezone-aware.
        valid_days: validity of every certificate, days, 1–36500.
        users: the masters allowed in ``site.auth`` (letters, digits, ``_``, ``-``).
        force: overwrite the deployment files in a folder that is not empty.

    Raises:
        LinkError: naming the folder if it is not empty (without ``force``), is a file, or
            cannot be written; or naming the option that is out of range.
    """
    directory = Path(directory)
    if now.tzinfo is None:
        raise LinkError("write_deployment: now must be timezone-aware (e.g. UTC)")
    if isinstance(valid_days, bool) or not isinstance(valid_days, int):
        raise LinkError(f"valid_days={valid_days!r} must be a whole number of days, 1 to 36500")
    if not 1 <= valid_days <= 36500:
        raise LinkError(f"valid_days={valid_days!r} must be a whole number of days, 1 to 36500")
    users = tuple(users)
    bad = [u for u in users if not (isinstance(u, str) and u and _is_name(u))]
    if not users or bad or len(set(users)) != len(users):
        raise LinkError(
            f"users {list(users)!r} must be distinct non-empty names of letters, digits, _ or -"
        )
    _prepare(directory, force=force)
    # Imported here: cryptography takes ~60 ms to import, and teletwin.link is imported by
    # every command while only `teletwin keys init` needs it.
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    not_after = now + dt.timedelta(days=valid_days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "teletwin deployment CA")])
    ca_ski = x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key())
    ca_cert = (
        _builder(ca_name, ca_name, ca_key.public_key(), now, not_after)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(ca=True), critical=True)
        .add_extension(ca_ski, critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    files: dict[str, tuple[bytes, int]] = {
        "ca.pem": (ca_cert.public_bytes(serialization.Encoding.PEM), _PUBLIC_MODE),
        "ca.key": (_pem(ca_key), _SECRET_MODE),
    }
    for role in ("site", "master"):
        key = ec.generate_private_key(ec.SECP256R1())
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"teletwin {role}")])
        cert = (
            _builder(subject, ca_name, key.public_key(), now, not_after)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_key_usage(ca=False), critical=True)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(
                x509.SubjectAlternativeName(
                    [
                        x509.DNSName("localhost"),
                        x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
                        x509.IPAddress(ipaddress.ip_address("::1")),
                    ]
                ),
                critical=False,
            )
            .add_extension(
                x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False
            )
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski),
                critical=False,
            )
            .sign(ca_key, hashes.SHA256())
        )
        files[f"{role}.pem"] = (cert.public_bytes(serialization.Encoding.PEM), _PUBLIC_MODE)
        files[f"{role}.key"] = (_pem(key), _SECRET_MODE)
    lines = [f"{u}:{secrets.token_urlsafe(24)}" for u in users]
    files["site.auth"] = ("".join(f"{ln}\n" for ln in lines).encode(), _SECRET_MODE)
    files["master.auth"] = (f"{lines[0]}\n".encode(), _SECRET_MODE)
    for name in DEPLOYMENT_FILES:
        data, mode = files[name]
        _write(directory / name, data, mode)
    return Deployment(directory=directory, users=users, not_after=not_after)


def _builder(
    subject: x509.Name,
    issuer: x509.Name,
    public_key: ec.EllipticCurvePublicKey,
    now: dt.datetime,
    not_after: dt.datetime,
) -> x509.CertificateBuilder:
    from cryptography import x509

    return (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer)
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        # A minute of slack: the two machines' clocks differ (issue 11 item 4).
        .not_valid_before(now - dt.timedelta(minutes=1))
        .not_valid_after(not_after)
    )


def _key_usage(*, ca: bool) -> x509.KeyUsage:
    from cryptography import x509

    return x509.KeyUsage(
        digital_signature=not ca,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=ca,
        crl_sign=ca,
        encipher_only=False,
        decipher_only=False,
    )


def _pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _is_name(text: str) -> bool:
    return all(c.isascii() and (c.isalnum() or c in "_-") for c in text)


def _prepare(directory: Path, *, force: bool) -> None:
    if directory.exists() and not directory.is_dir():
        raise LinkError(f"{directory}: is a file; expected a folder for the deployment keys")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        not_empty = any(directory.iterdir())
    except OSError as exc:
        raise LinkError(f"{directory}: cannot create the folder ({exc.strerror})") from exc
    if not_empty and not force:
        raise LinkError(f"{directory}: is not empty; use --force to overwrite its deployment files")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise LinkError(f"{directory}: cannot write into the folder (permission denied)")


def _write(path: Path, data: bytes, mode: int) -> None:
    # Create with the final mode (a key is never readable by others, even for a moment),
    # replacing an older file atomically.
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
        with os.fdopen(fd, "wb") as f:
            os.fchmod(fd, mode)  # O_CREAT's mode is masked by the umask; this is not
            f.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise LinkError(f"{path}: cannot write ({exc.strerror})") from exc
