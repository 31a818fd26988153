"""Certificates and credentials for the OPC UA link.

:func:`make_self_signed` writes a self-signed X.509 certificate (DER) and its RSA key (PEM,
readable by the owner only) for an OPC UA application, with the application URI, host names and
addresses in the subject alternative name, as OPC UA peers check them.  Passwords never appear on a
command line: they come from an environment variable or a file.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import ipaddress
import os
import re
import socket
import stat
from dataclasses import dataclass
from pathlib import Path

from flexmpc._io import ensure_dir, write_bytes
from flexmpc.errors import InputError

__all__ = [
    "PASSWORD_ENV",
    "ClientSecurity",
    "ServerSecurity",
    "application_uri_of",
    "cert_fingerprint",
    "CLOCK_SKEW_S",
    "cert_date_problem",
    "check_cert_dates",
    "check_host_name",
    "check_key_file",
    "check_key_matches",
    "resolve_host",
    "make_self_signed",
    "read_password",
    "uris_of",
]

#: Environment variable holding the OPC UA user's password.
PASSWORD_ENV = "FLEXMPC_OPCUA_PASSWORD"

#: Largest certificate, key or password file read, bytes.
MAX_CREDENTIAL_BYTES = 1 << 20

#: Clock difference tolerated between this computer and a certificate's issuer, s.
CLOCK_SKEW_S = 300.0

_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
#: Name-resolution failures that mean "no such name" (an input error), not "the resolver is down".
_NO_SUCH_NAME = {getattr(socket, n) for n in ("EAI_NONAME", "EAI_NODATA", "EAI_ADDRFAMILY",
                                               "EAI_SERVICE", "EAI_FAMILY")
                 if hasattr(socket, n)}


def _is_host_name(host: str) -> bool:
    if not isinstance(host, str):
        return False
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        pass
    if not host.isascii() or not 1 <= len(host) <= 253:
        return False
    labels = host[:-1].split(".") if host.endswith(".") else host.split(".")
    # RFC 1123 2.1: a name's top-level label is not all digits, so a string of digits and dots
    # that is not a valid IPv4 address (999.1.1.1, 1.2.3) is neither an address nor a name
    return all(_LABEL.match(lab) for lab in labels) and not labels[-1].isdigit()


def check_host_name(host: str, option: str = "host") -> str:
    """``host`` if it is an IP address or a DNS name (RFC 1123 labels), else :class:`InputError`.

    Nothing is resolved: the check is on the text alone.  Dotted decimal must be a valid IPv4
    address (four octets 0 to 255); a name's labels are letters, digits and ``-`` (not first
    or last), 1 to 63 characters each, 253 in all, and its last label is not all digits.
    """
    if not _is_host_name(host):
        raise InputError(
            f"{option} {host!r} is neither an IP address (IPv4 a.b.c.d with each part 0 to 255, "
            "or IPv6) nor a host name (labels of letters, digits and '-', at most 63 "
            "characters each, 253 in all, the last not all digits)", param=option
        )
    return host


def resolve_host(host: str, port: int, option: str = "host", *, passive: bool = False) -> None:
    """Resolve ``host`` once, turning "no such name" into :class:`InputError`.

    Parameters
    ----------
    host : str
        A host name or address (checked with :func:`check_host_name` first).
    port : int
    option : str
        The option named in the message.
    passive : bool
        For a bind address rather than a peer.

    Raises
    ------
    InputError
        The name is not known to the resolver.  A resolver that does not answer (``EAI_AGAIN``)
        is not an input error and is left to the bind or the connection.
    """
    check_host_name(host, option)
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                           flags=socket.AI_PASSIVE if passive else 0)
    except socket.gaierror as exc:
        if exc.errno in _NO_SUCH_NAME:
            raise InputError(f"{option} {host!r} cannot be resolved to an address "
                             f"({exc.strerror or exc}): give an IP address or a name this "
                             "computer knows", param=option) from None
    except (OSError, UnicodeError) as exc:
        raise InputError(f"{option} {host!r} cannot be resolved: {exc}", param=option) from None


def _utc(value) -> _dt.datetime:
    return value if value.tzinfo is not None else value.replace(tzinfo=_dt.UTC)


def cert_date_problem(cert, *, now: _dt.datetime | None = None,
                      skew_s: float = CLOCK_SKEW_S, what: str = "certificate") -> str | None:
    """Why ``cert`` is not valid now (its dates, with ``skew_s`` of tolerance), or ``None``.

    Parameters
    ----------
    cert : cryptography.x509.Certificate or bytes
        The certificate (DER bytes accepted).
    now : datetime, optional
        This computer's time (UTC; default: now).
    skew_s : float
        Clock difference tolerated on either date, s (default :data:`CLOCK_SKEW_S`, 5 min).
    what : str
        What the certificate is, for the message.

    Returns
    -------
    str or None
        A message that names both clocks (this computer's time and the certificate's dates).
    """
    if isinstance(cert, bytes | bytearray):
        # lazy: cryptography is slow to import; only certificates need it
        from cryptography import x509

        try:
            cert = x509.load_der_x509_certificate(bytes(cert))
        except ValueError:
            return f"{what} is not a DER certificate"
    now = _utc(now or _dt.datetime.now(_dt.UTC))
    before = _utc(getattr(cert, "not_valid_before_utc", None) or cert.not_valid_before)
    after = _utc(getattr(cert, "not_valid_after_utc", None) or cert.not_valid_after)
    skew = _dt.timedelta(seconds=float(skew_s))
    fmt = "%Y-%m-%d %H:%M:%S UTC"
    dates = (f"valid from {before.strftime(fmt)} to {after.strftime(fmt)}; this computer's "
             f"clock reads {now.strftime(fmt)} (tolerance {float(skew_s):g} s)")
    if now + skew < before:
        return f"{what} is not valid yet: {dates}; check both clocks"
    if now - skew > after:
        return f"{what} has expired: {dates}; make a new one with `flexmpc certs`"
    return None


def check_cert_dates(cert, option: str = "certificate", *, now: _dt.datetime | None = None,
                     skew_s: float = CLOCK_SKEW_S) -> None:
    """Refuse a certificate outside its validity dates (:func:`cert_date_problem`).

    ``cert`` is a certificate, DER bytes or a path to a DER or PEM file.

    Raises
    ------
    InputError
        Expired or not yet valid, beyond ``skew_s``.
    """
    label = option
    if isinstance(cert, str | Path):
        label = f"{option} {str(cert)!r}"
        cert = _load_cert(cert, option)
    why = cert_date_problem(cert, now=now, skew_s=skew_s, what=label)
    if why is not None:
        raise InputError(why, param=option)


def check_key_file(path: str | Path, option: str = "key_path") -> None:
    """Refuse a private key file that others could read or that another user owns.

    Raises
    ------
    InputError
        Not a regular file, readable or writable by the group or others (mode & 0o066), or not
        owned by this process's user.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise InputError(f"{option} {str(p)!r} cannot be read: {exc.strerror or exc}", param=option) from None
    if not stat.S_ISREG(st.st_mode):
        return  # the reader names it (not a regular file)
    if st.st_mode & 0o066:
        raise InputError(
            f"{option} {str(p)!r} has mode {stat.S_IMODE(st.st_mode):04o}: a private key must not "
            f"be readable or writable by the group or others (chmod 600 {str(p)!r})", param=option
        )
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        raise InputError(
            f"{option} {str(p)!r} belongs to user id {st.st_uid}, not to this user "
            f"({os.geteuid()}): a private key must be the user's own", param=option
        )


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
        Made with mode 0700 if missing; an existing directory that the group or others may
        read or write is refused (the key is written there with mode 0600).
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
    # lazy: cryptography is slow to import; only certificates need it
    from cryptography import x509
    from cryptography.hazmat.primitives import (
        hashes,
        serialization,
    )
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import (
        ExtendedKeyUsageOID,
        NameOID,
    )

    if not name or len(name) > 64 or not all(c.isascii() and (c.isalnum() or c in "-_") for c in name):
        raise InputError(f"name must be 1 to 64 ASCII letters, digits, '-' or '_', got {name!r}",
                         param="name")
    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= 3650:
        raise InputError(f"days must be an integer in [1, 3650], got {days!r}", param="days")
    if key_bits not in (2048, 3072, 4096):
        raise InputError(f"key_bits must be 2048, 3072 or 4096, got {key_bits}")
    hosts = tuple(check_host_name(h) for h in hosts)
    out = Path(out_dir)
    cert_path, key_path = out / f"{name}_cert.der", out / f"{name}_key.pem"
    for p in (cert_path, key_path):
        if (p.exists() or p.is_symlink()) and not overwrite:
            raise InputError(f"{str(p)!r} exists (overwrite replaces it)", param="overwrite")
        if p.is_dir():
            raise InputError(f"{str(p)!r} is a directory")
    _check_key_dir(out)
    ensure_dir(out, secret=True)
    key = rsa.generate_private_key(public_exponent=65537, key_size=key_bits)
    uri = f"urn:flexmpc:{name}"
    subject = x509.Name([
        x509.NameAttribute(NameOID.COMMON_NAME, f"flexmpc {name}"),
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "flexmpc"),
    ])
    alt: list[x509.GeneralName] = [x509.UniformResourceIdentifier(uri)]
    own = socket.gethostname()
    names = list(dict.fromkeys((*hosts, *((own,) if _is_host_name(own) else ()))))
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
    write_bytes(key_path, key_bytes, secret=True)
    write_bytes(cert_path, cert.public_bytes(serialization.Encoding.DER))
    return cert_path, key_path


def _check_key_dir(out: Path) -> None:
    """Refuse an existing directory that the group or others may read or write (a new one is
    made 0700 by :func:`~flexmpc._io.ensure_dir`)."""
    if out.is_dir():
        mode = stat.S_IMODE(out.stat().st_mode)
        if mode & 0o066:
            raise InputError(
                f"--out {str(out)!r} has mode {mode:04o}: a private key is written only into a "
                f"directory that the group and others can neither read nor write (mode 0700; "
                f"chmod 700 {str(out)!r}, or name a new directory and it is made 0700)",
                )


def _read_credential(path: str | Path, option: str) -> bytes:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{option} {str(p)!r} does not exist (make one with `flexmpc certs`)", param=option)
    if not p.is_file():
        raise InputError(f"{option} {str(p)!r} is not a regular file", param=option)
    try:
        size = p.stat().st_size
        if size > MAX_CREDENTIAL_BYTES:
            raise InputError(f"{option} {str(p)!r} is {size} bytes; at most {MAX_CREDENTIAL_BYTES}", param=option)
        return p.read_bytes()
    except OSError as exc:
        raise InputError(f"{option} {str(p)!r} cannot be read: {exc.strerror or exc}", param=option) from None


def _load_cert(path: str | Path, option: str = "certificate"):
    # lazy: cryptography is slow to import; only certificates need it
    from cryptography import x509

    data = _read_credential(path, option)
    try:
        return x509.load_der_x509_certificate(data)
    except ValueError:
        try:
            return x509.load_pem_x509_certificate(data)
        except ValueError:
            raise InputError(f"{option} {str(path)!r} is not a DER or PEM certificate", param=option) from None


def _load_key(path: str | Path, option: str = "key_path"):
    # lazy: cryptography is slow to import; only certificates need it
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import rsa

    data = _read_credential(path, option)
    check_key_file(path, option)
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as exc:
        why = "it is encrypted" if isinstance(exc, TypeError) else "it is not a PEM private key"
        raise InputError(f"{option} {str(path)!r} cannot be used: {why}", param=option) from None
    except Exception as exc:  # noqa: BLE001 - the parser's unsupported-algorithm errors
        raise InputError(f"{option} {str(path)!r} is not a usable private key: {exc}", param=option) from None
    if not isinstance(key, rsa.RSAPrivateKey):
        raise InputError(f"{option} {str(path)!r} is not an RSA key (Basic256Sha256 needs RSA)", param=option)
    return key


def cert_fingerprint(der: bytes) -> str:
    """SHA-256 fingerprint of a DER certificate, as colon-separated hex."""
    h = hashlib.sha256(der).hexdigest().upper()
    return ":".join(h[i : i + 2] for i in range(0, len(h), 2))


def check_key_matches(cert_path: str | Path, key_path: str | Path, cert_option: str = "cert_path",
                      key_option: str = "key_path") -> None:
    """Refuse a private key that is not the key of the certificate."""
    # lazy: cryptography is slow to import; only certificates need it
    from cryptography.hazmat.primitives import serialization

    cert = _load_cert(cert_path, cert_option)
    key = _load_key(key_path, key_option)
    fmt = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    if cert.public_key().public_bytes(*fmt) != key.public_key().public_bytes(*fmt):
        raise InputError(
            f"{key_option} {str(key_path)!r} is not the private key of {cert_option} "
            f"{str(cert_path)!r} (their public keys differ)", param=(key_option, cert_option)
        )


def uris_of(cert) -> list[str]:
    """The URIs in a certificate's subject alternative name."""
    # lazy: cryptography is slow to import; only certificates need it
    from cryptography import x509

    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
        return list(san.value.get_values_for_type(x509.UniformResourceIdentifier))
    except x509.ExtensionNotFound:
        return []


def application_uri_of(cert_path: str | Path) -> str:
    """The first URI in the certificate's subject alternative name."""
    uris = uris_of(_load_cert(cert_path))
    if not uris:
        raise InputError(f"certificate {str(cert_path)!r} names no application URI")
    return uris[0]


def cert_der(path: str | Path) -> bytes:
    """The certificate at ``path`` as DER bytes."""
    # lazy: cryptography is slow to import; only certificates need it
    from cryptography.hazmat.primitives import serialization

    return _load_cert(path).public_bytes(serialization.Encoding.DER)


def read_password(password_file: str | Path | None = None) -> str | None:
    """The password from ``password_file`` (first line) or from :data:`PASSWORD_ENV`.

    Raises
    ------
    InputError
        A missing, unreadable, oversized or non-UTF-8 file, or an empty password.
    """
    if password_file is not None:
        data = _read_credential(password_file, "password_file")
        try:
            lines = data.decode("utf-8").splitlines()
        except UnicodeDecodeError:
            raise InputError(f"password_file {str(password_file)!r} is not UTF-8 text",
                             param="password_file") from None
        if not lines or not lines[0]:
            raise InputError(f"password_file {str(password_file)!r}: its first line is empty",
                             param="password_file")
        return lines[0]
    pw = os.environ.get(PASSWORD_ENV)
    return pw if pw else None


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
                    "a secure server needs cert_path and key_path (make them with `flexmpc "
                    "certs`); insecure runs without security",
                    param=("cert_path", "key_path", "insecure"),
                )
            check_cert_dates(self.cert_path, "cert_path")
            application_uri_of(self.cert_path)
            check_key_matches(self.cert_path, self.key_path)
            if not self.users:
                raise InputError(
                    f"a secure server needs a user: users with the password in ${PASSWORD_ENV} "
                    "or password_file", param=("users", "password_file")
                )
        elif self.users:
            raise InputError(
                "insecure sends user names and passwords in clear text; it takes no users "
                "(anonymous access, loopback tests only)", param=("insecure", "users")
            )
        for p in self.trusted_client_certs:
            _load_cert(p, "trusted_client_certs")


@dataclass(frozen=True)
class ClientSecurity:
    """How the client connects.

    Attributes
    ----------
    cert_path, key_path : Path or None
        The client's certificate and key; required unless ``insecure``.
    server_cert_path : Path or None
        The server certificate to pin; required unless ``insecure`` (a server presenting
        another certificate is refused before any login is sent).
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
                    "a secure connection needs cert_path and key_path (make them with `flexmpc "
                    "certs`); insecure connects without security",
                    param=("cert_path", "key_path", "insecure"),
                )
            check_cert_dates(self.cert_path, "cert_path")
            application_uri_of(self.cert_path)
            check_key_matches(self.cert_path, self.key_path)
            if self.server_cert_path is None:
                raise InputError(
                    "a secure connection needs the server's certificate to pin: server_cert_path "
                    "(the server's certificate file, copied from the server); without it any "
                    "server could answer and receive the login", param="server_cert_path"
                )
            check_cert_dates(self.server_cert_path, "server_cert_path")
        elif self.user is not None or self.password is not None:
            raise InputError(
                "insecure would send the password in clear text; it takes no user or "
                "password (anonymous access, loopback tests only)", param=("insecure", "user")
            )
        if self.user is not None and self.password is None:
            raise InputError(f"user {self.user!r} needs a password in ${PASSWORD_ENV} or "
                             "password_file", param=("user", "password_file"))
