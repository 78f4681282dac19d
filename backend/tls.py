"""TLS for `genu serve` on a clinic network: the certificate's files, a self-signed one for a demo,
and the refusal to serve beyond loopback in plain HTTP (passwords and patient data would cross the
network readable by anyone on it)."""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from backend.settings import BackendSettings
from controller.contract.errors import ConfigurationError

#: A demo certificate's lifetime.
SELF_SIGNED_DAYS = 30


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_exposure(settings: BackendSettings) -> None:
    """Refuse to listen beyond loopback without TLS, and TLS settings that are half given."""
    if (settings.tls_cert_path is None) != (settings.tls_key_path is None):
        raise ConfigurationError("TLS needs both tls_cert_path and tls_key_path (--tls-cert, --tls-key)")
    for path in (settings.tls_cert_path, settings.tls_key_path):
        if path is not None and not path.is_file():
            raise ConfigurationError(f"TLS file {path} does not exist")
    if not is_loopback(settings.host) and not settings.tls_enabled:
        raise ConfigurationError(
            f"host={settings.host!r} serves beyond this machine, in plain HTTP: refused. Give a"
            " certificate (--tls-cert FILE --tls-key FILE, or --self-signed for a demo), or keep"
            " --host 127.0.0.1 behind a TLS reverse proxy on this machine (GENU_TRUSTED_PROXIES=127.0.0.1,"
            " GENU_COOKIE_SECURE=true; docs/security.md)"
        )


def make_self_signed(folder: Path, host: str) -> tuple[Path, Path]:
    """A self-signed certificate for `host` (plus localhost and 127.0.0.1), key 0600; browsers
    will warn about it: for a demo, not for a clinic."""
    folder.mkdir(parents=True, exist_ok=True)
    key = ec.generate_private_key(ec.SECP256R1())
    names: list[x509.GeneralName] = [
        x509.DNSName("localhost"),
        x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
    ]
    for name in {host, socket.gethostname()}:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            if name and name != "localhost":
                names.append(x509.DNSName(name))
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "Genu demo")])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=SELF_SIGNED_DAYS))
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    cert_path, key_path = folder / "genu-self-signed.crt", folder / "genu-self-signed.key"
    fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(
            key.private_bytes(
                serialization.Encoding.PEM,
                serialization.PrivateFormat.PKCS8,
                serialization.NoEncryption(),
            )
        )
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path
