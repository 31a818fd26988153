"""Start and stop the HMI's own process (``spawn``); options checked before anything starts.

The loop's process creates the rings (:class:`~flexmpc.hmi.link.HmiLink`), then
:func:`start_hmi` spawns a process that attaches to them and serves the page.  The loop's process
never serves a browser.
"""

from __future__ import annotations

import ipaddress
import logging
import multiprocessing as mp
import os
import secrets
import signal
import tempfile
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import wait as _wait_any
from pathlib import Path

from flexmpc.errors import InputError
from flexmpc.runtime.security import check_cert_dates, check_key_file, check_key_matches

__all__ = [
    "TOKEN_ENV",
    "HmiProcess",
    "parse_bind",
    "is_loopback",
    "resolve_token",
    "check_tls",
    "start_hmi",
    "HmiWatchdog",
    "ordinary_scheduling",
]

TOKEN_ENV = "FLEXMPC_HMI_TOKEN"
_log = logging.getLogger("flexmpc.hmi")


def parse_bind(text: str, option: str = "--hmi") -> tuple[str, int]:
    """``[HOST:]PORT`` to ``(host, port)``; the host defaults to 127.0.0.1.

    The host is checked as text (an IP address or an RFC 1123 name), never resolved here.
    """
    # lazy: security pulls in nothing heavy, but keep the import beside its one use
    from flexmpc.runtime.security import check_host_name

    host, _, port_s = str(text).rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_s)
    except ValueError:
        raise InputError(f"{option} {text!r} must be [HOST:]PORT, e.g. 8050 or 0.0.0.0:8050") from None
    check_port(port, option)
    try:
        check_host_name(host, option)
    except InputError:
        raise InputError(f"{option} {text!r}: the host {host!r} is neither an IP address (IPv4 "
                         "a.b.c.d with each part 0 to 255, or IPv6) nor a host name (RFC 1123)"
                         ) from None
    return host, port


def check_port(port: int, option: str = "--port") -> None:
    """Refuse a port outside 0..65535 (0: any free port)."""
    if not 0 <= int(port) <= 65535:
        raise InputError(f"{option} {port!r} must be a TCP port in 0..65535 (0: any free port)")


def is_loopback(host: str) -> bool:
    """Whether ``host`` names the loopback interface only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def resolve_token(environ=None) -> tuple[str, bool]:
    """The token from ``$FLEXMPC_HMI_TOKEN``, else a new one; and whether it was generated."""
    env = os.environ if environ is None else environ
    given = env.get(TOKEN_ENV, "")
    if given:
        if len(given) < 16:
            raise InputError(f"${TOKEN_ENV} must be at least 16 characters long")
        return given, False
    return secrets.token_urlsafe(24), True


def check_tls(host: str, cert: Path | None, key: Path | None, insecure_http: bool) -> bool:
    """Whether to serve HTTPS; refuse a non-loopback bind without a certificate.

    The certificate must be within its validity dates and the key its own, a private key file
    of this user that the group and others cannot read (as the OPC UA keys,
    :func:`flexmpc.runtime.security.check_key_file`).  Plain HTTP off loopback
    (``insecure_http``) is allowed with a warning.

    Returns
    -------
    bool
        ``True``: HTTPS with ``cert`` and ``key``.
    """
    if (cert is None) != (key is None):
        raise InputError("--hmi-cert and --hmi-key go together (make them with `flexmpc certs`)")
    for p, opt in ((cert, "--hmi-cert"), (key, "--hmi-key")):
        if p is not None and not Path(p).is_file():
            raise InputError(f"{opt} {str(p)!r} does not exist")
    if cert is not None:
        check_key_file(key, "--hmi-key")
        check_cert_dates(cert, "--hmi-cert")
        check_key_matches(cert, key, "--hmi-cert", "--hmi-key")
        return True
    if not is_loopback(host):
        if not insecure_http:
            raise InputError(
                f"the HMI bound to {host!r} (not loopback) serves HTTPS: give --hmi-cert and --hmi-key "
                "(`flexmpc certs --out pki --name hmi --host HOST`), or --insecure-http"
            )
        _log.warning(
            "the HMI on %s serves plain HTTP (--insecure-http): the token, the session cookie, "
            "the page's secret and every action cross the network in clear text; anyone on the "
            "path can read them and act as the operator", host)
    return False


@dataclass
class HmiProcess:
    """The running HMI process.

    Attributes
    ----------
    process : multiprocessing.Process
    base : str
        The page's address without the token, e.g. ``http://127.0.0.1:8050/``.
    port : int
        The bound port.
    config : HmiConfig
        What it was started with (a restart uses it again, on the bound port).
    """

    process: mp.process.BaseProcess
    base: str
    port: int
    config: object = None

    @property
    def url(self) -> str:
        """The page's address with the token (to open it; print it only for a generated token)."""
        return f"{self.base}?token={self.config.token}" if self.config is not None else self.base

    def address(self, show_token: bool) -> str:
        """The address to print or log: with the token only when ``show_token``."""
        return self.url if show_token else self.base

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the server (SIGTERM, then kill after ``timeout_s``)."""
        p = self.process
        if p.is_alive():
            p.terminate()
            p.join(timeout_s)
            if p.is_alive():
                p.kill()
                p.join(timeout_s)


def start_hmi(config, *, timeout_s: float = 60.0) -> HmiProcess:
    """Spawn the HMI process for ``config`` (:class:`~flexmpc.hmi.server.HmiConfig`) and wait
    until it listens.

    Raises
    ------
    InputError
        The address cannot be bound (in use, not an address of this machine, a name that does
        not resolve) or the certificate is refused.
    """
    ctx = mp.get_context("spawn")
    port = ctx.Value("i", -1, lock=False)
    error = ctx.Array("c", 512, lock=False)
    ready = ctx.Event()
    proc = ctx.Process(
        target=_serve, args=(config.to_json(), ready, port, error), name="flexmpc-hmi", daemon=True
    )
    proc.start()
    if not ready.wait(timeout_s) or port.value < 0:
        msg = error.value.decode(errors="replace") or "the HMI process did not start"
        if proc.is_alive():
            proc.terminate()
        proc.join(5.0)
        raise InputError(f"HMI on {config.host}:{config.port}: {msg}")
    scheme = "https" if config.cert_path else "http"
    host = f"[{config.host}]" if ":" in config.host else config.host
    return HmiProcess(proc, f"{scheme}://{host}:{port.value}/", int(port.value), config)


@dataclass
class HmiWatchdog:
    """Watch the HMI process from a thread of the loop's process; restart it if it dies.

    Start it before the loop asks for real-time scheduling: the thread (and every process it
    spawns) keeps the ordinary scheduling it started with.

    Parameters
    ----------
    hmi : HmiProcess
    show_token : bool
        Log the restarted page's address with the token (only for a generated token).
    max_restarts : int
        Restarts at most; after that the run goes on without its page.
    on_warning : callable, optional
        Called with each warning's text (besides the log), e.g. to print it.
    clock : callable
        Wall time, s.

    Attributes
    ----------
    warnings : list of dict
        ``{"wall_time", "message"}`` of each death and restart, for the run's JSON.
    restarts : int
    """

    hmi: HmiProcess
    show_token: bool = False
    max_restarts: int = 3
    on_warning: object = None
    clock: object = time.time
    warnings: list = field(default_factory=list)
    restarts: int = 0

    def __post_init__(self) -> None:
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._watch, name="flexmpc-hmi-watchdog",
                                        daemon=True)

    def start(self) -> HmiWatchdog:
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop watching (before the run stops the HMI itself)."""
        self._stop.set()
        self._thread.join(5.0)

    def _warn(self, message: str) -> None:
        with self._lock:
            self.warnings.append({"wall_time": self.clock(), "message": message})
        _log.warning("%s", message)
        if self.on_warning is not None:
            self.on_warning(message)

    def _watch(self) -> None:
        while not self._stop.is_set():
            proc = self.hmi.process
            _wait_any([proc.sentinel], timeout=0.25)
            if self._stop.is_set() or proc.is_alive():
                continue
            code = proc.exitcode
            how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit {code}"
            if self.restarts >= self.max_restarts:
                self._warn(f"the HMI process stopped ({how}); not restarted (already "
                           f"{self.restarts} restarts): the run goes on without its page")
                return
            self.restarts += 1
            self._warn(f"the HMI process stopped ({how}); restarting it ({self.restarts} of "
                       f"{self.max_restarts})")
            cfg = self.hmi.config
            try:
                cfg = type(cfg).from_json(cfg.to_json())
                cfg.port = self.hmi.port
                new = start_hmi(cfg)
            except (InputError, OSError) as exc:
                self._warn(f"the HMI could not be restarted: {exc}; the run goes on without "
                           "its page")
                return
            self.hmi.process, self.hmi.base, self.hmi.port = new.process, new.base, new.port
            self._warn(f"HMI restarted ({self.restarts} of {self.max_restarts}) at "
                       f"{new.address(self.show_token)}")

    def report(self) -> dict:
        """What the run's JSON records: restarts and the warnings."""
        with self._lock:
            return {"restarts": self.restarts, "warnings": list(self.warnings)}


def ordinary_scheduling(nice: int = 10) -> None:
    """Give up what the loop's process was granted: the ordinary policy, every CPU, nice 10.

    A spawned process inherits its parent's scheduling (``SCHED_FIFO``, the CPU the loop is
    pinned to, a negative nice value); the HMI must never compete with the loop for a core.
    """
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
    if hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, range(os.cpu_count() or 1))
        except OSError:
            pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except (AttributeError, OSError):
        pass


def _ssl_context(cert_path: str, key_path: str):
    # lazy: ssl and cryptography only when serving HTTPS
    import ssl

    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    data = Path(cert_path).read_bytes()
    try:
        cert = x509.load_der_x509_certificate(data)
    except ValueError:
        cert = x509.load_pem_x509_certificate(data)
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    with tempfile.TemporaryDirectory(prefix="flexmpc-hmi-") as tmp:
        pem = Path(tmp) / "cert.pem"
        pem.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        ctx.load_cert_chain(str(pem), str(key_path))
    return ctx


def _serve(config_json: str, ready, port, error) -> None:  # pragma: no cover - child process
    """The HMI process: attach, bind, serve until SIGTERM or the loop's process goes."""
    # lazy: the server's imports are the child process's, not the loop's
    import asyncio

    from flexmpc.hmi.server import HmiConfig

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle
    ordinary_scheduling()
    logging.basicConfig(level=logging.WARNING)

    async def main() -> None:
        # lazy: aiohttp loads in the HMI's own process only, not in the loop's
        from flexmpc.hmi.server import POLL, serve

        cfg = HmiConfig.from_json(config_json)
        try:
            ssl_ctx = _ssl_context(cfg.cert_path, cfg.key_path) if cfg.cert_path else None
            server, runner, listener, bound = await serve(cfg, ssl_ctx)
        except (OSError, ValueError) as exc:
            error.value = (getattr(exc, "strerror", None) or str(exc)).encode()[:500]
            ready.set()
            return
        port.value = bound
        ready.set()
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        loop.add_signal_handler(signal.SIGTERM, stop.set)
        poll = runner.app[POLL]
        waiter = asyncio.create_task(stop.wait())
        await asyncio.wait({poll, waiter}, return_when=asyncio.FIRST_COMPLETED)
        listener.close()
        await runner.cleanup()

    try:
        asyncio.run(main())
    except SystemExit:
        pass
