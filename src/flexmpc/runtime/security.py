"""Certificates and credentials for the OPC UA link.

:func:`make_self_signed` writes a self-signed X.509 certificate (DER) and its RSA key (PEM,
readable by the owner only) for an OPC UA application, with the application URI, host names and
addresses in the subject alternative name, as OPC UA peers check them.  Passwords never appear on a
command line: they come from an environment variable or a file.
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import os
import socket
from dataclasses import dataclass
from pathlib import Path

from flexmpc.errors import InputError

__all__ = [
    "PASSWORD_ENV",
    "ClientSecurity",
    "ServerSecurity",
    "application_uri_of",
    "make_self_signed",
    "read_password",
]

#: Environment variable holding the OPC UA user's password.
PASSWORD_ENV = "FLEXMPC_OPCUA_PASSWORD"


def make_self_signed(
    out_dir: str | Path,
    name: str = "server",
    *,
    hosts: tuple[str, ...] = ("127.0.0.1", "localhost"),
    days: int = 365,
    key_bits: int = 2048,
    overwrite: bool = False,
) -> tuple[Path, Path]:
    """Write ``NAME_cert.der`` and ``NAME_key.pem`` in ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
    name : str
        Application name; the application URI is ``urn:flexmpc:NAME``.
    hosts : tuple of str
        Host names and IP addresses the certificate names (the machine's own host name is added).
    days : int
        Validity, days.
    key_bits : int
        RSA key size, bits (2048 to 4096; Basic256Sha256 allows these).
    overwrite : bool
        Replace existing files.

    Returns
    -------
    (Path, Path)
        The certificate and the key.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    if not name or not all(c.isalnum() or c in "-_" for c in name):
        raise InputError(f"--name must be letters, digits, '-' or '_', got {name!r}")
    if not 1 <= days <= 3650:
        raise InputError(f"--days must be in [1, 3650], got {days}")
    if key_bits not in (2048, 3072, 4096):
        raise InputError(f"key_bits must be 2048, 3072 or 4096, got {key_bits}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cert_path, key_path = out / f"{name}_cert.der", out / f"{name}_key.pem"
    for p in (cert_path, key_path):
        if p.exists() and not overwrite:
            raise InputError(f"{str(p)!r} exists (pass --force to replace it)")
    key = rsa.generate_private_key(public_exponent=65537, key_size=key_bits)
    uri = f"urn:flexmpc:{name}"
    subject = x509.Name([
        x509.NameAttribute(NameOID.COMMON_NAME, f"flexmpc {name}"),
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "flexmpc"),
    ])
    alt: list[x509.GeneralName] = [x509.UniformResourceIdentifier(uri)]
    names = list(dict.fromkeys((*hosts, socket.gethostname())))
    for h in names:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            alt.append(x509.DNSName(h))
    now = _dt.datetime.now(_dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - _dt.timedelta(minutes=5))
        .not_valid_after(now + _dt.timedelta(days=days))
        .add_extension(x509.SubjectAlternativeName(alt), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True, content_commitment=True, key_encipherment=True,
                data_encipherment=True, key_agreement=False, key_cert_sign=False, crl_sign=False,
                encipher_only=False, decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    key_bytes = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.TraditionalOpenSSL,
        serialization.NoEncryption(),
    )
    tmp_key = key_path.with_name(f".{key_path.name}.tmp")
    fd = os.open(tmp_key, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(key_bytes)
    os.replace(tmp_key, key_path)
    tmp_cert = cert_path.with_name(f".{cert_path.name}.tmp")
    tmp_cert.write_bytes(cert.public_bytes(serialization.Encoding.DER))
    os.replace(tmp_cert, cert_path)
    return cert_path, key_path


def _load_cert(path: str | Path):
    from cryptography import x509

    p = Path(path)
    if not p.is_file():
        raise InputError(f"certificate {str(p)!r} does not exist")
    data = p.read_bytes()
    try:
        return x509.load_der_x509_certificate(data)
    except ValueError:
        try:
            return x509.load_pem_x509_certificate(data)
        except ValueError:
            raise InputError(f"{str(p)!r} is not a DER or PEM certificate") from None


def application_uri_of(cert_path: str | Path) -> str:
    """The first URI in the certificate's subject alternative name."""
    from cryptography import x509

    cert = _load_cert(cert_path)
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
        uris = san.value.get_values_for_type(x509.UniformResourceIdentifier)
    except x509.ExtensionNotFound:
        uris = []
    if not uris:
        raise InputError(f"certificate {str(cert_path)!r} names no application URI")
    return uris[0]


def cert_der(path: str | Path) -> bytes:
    """The certificate at ``path`` as DER bytes."""
    from cryptography.hazmat.primitives import serialization

    return _load_cert(path).public_bytes(serialization.Encoding.DER)


def read_password(password_file: str | Path | None = None) -> str | None:
    """The password from ``password_file`` (first line) or from :data:`PASSWORD_ENV`."""
    if password_file is not None:
        p = Path(password_file)
        if not p.is_file():
            raise InputError(f"--password-file {str(p)!r} does not exist")
        lines = p.read_text(encoding="utf-8").splitlines()
        return lines[0] if lines else ""
    return os.environ.get(PASSWORD_ENV)


def _check_file(path: Path | None, option: str) -> None:
    if path is not None and not Path(path).is_file():
        raise InputError(f"{option} {str(path)!r} does not exist (make one with `flexmpc certs`)")


@dataclass(frozen=True)
class ServerSecurity:
    """How the server admits clients.

    Attributes
    ----------
    cert_path, key_path : Path or None
        The server's certificate (DER or PEM) and key (PEM); required unless ``insecure``.
    trusted_client_certs : tuple of Path
        Only clients with one of these certificates may open a secure channel (empty: any
        certificate; the user name and password are still checked).
    users : dict
        User name to password; a client must log in as one of them (empty with ``insecure``:
        anonymous access).
    insecure : bool
        Security policy None (no signing, no encryption): loopback tests only.
    """

    cert_path: Path | None = None
    key_path: Path | None = None
    trusted_client_certs: tuple[Path, ...] = ()
    users: dict | None = None
    insecure: bool = False

    def __post_init__(self) -> None:
        if not self.insecure:
            if self.cert_path is None or self.key_path is None:
                raise InputError(
                    "a secure server needs --cert and --key (make them with `flexmpc certs`); "
                    "--insecure runs without security"
                )
            _check_file(self.cert_path, "--cert")
            _check_file(self.key_path, "--key")
            if not self.users:
                raise InputError(
                    f"a secure server needs a user: --user NAME with the password in ${PASSWORD_ENV} "
                    "or --password-file"
                )
        for p in self.trusted_client_certs:
            _check_file(p, "--trust")


@dataclass(frozen=True)
class ClientSecurity:
    """How the client connects.

    Attributes
    ----------
    cert_path, key_path : Path or None
        The client's certificate and key; required unless ``insecure``.
    server_cert_path : Path or None
        The server certificate to pin (``None``: taken from the server's endpoint list).
    user, password : str or None
    insecure : bool
        Security policy None.
    """

    cert_path: Path | None = None
    key_path: Path | None = None
    server_cert_path: Path | None = None
    user: str | None = None
    password: str | None = None
    insecure: bool = False

    def __post_init__(self) -> None:
        if not self.insecure:
            if self.cert_path is None or self.key_path is None:
                raise InputError(
                    "a secure connection needs --cert and --key (make them with `flexmpc certs`); "
                    "--insecure connects without security"
                )
            _check_file(self.cert_path, "--cert")
            _check_file(self.key_path, "--key")
            _check_file(self.server_cert_path, "--server-cert")
        if self.user is not None and self.password is None:
            raise InputError(f"--user {self.user!r} needs a password in ${PASSWORD_ENV} or --password-file")
