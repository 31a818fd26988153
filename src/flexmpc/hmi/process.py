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
from dataclasses import dataclass
from pathlib import Path

from flexmpc.errors import InputError

__all__ = [
    "TOKEN_ENV",
    "HmiProcess",
    "parse_bind",
    "is_loopback",
    "resolve_token",
    "check_tls",
    "start_hmi",
    "ordinary_scheduling",
]

TOKEN_ENV = "FLEXMPC_HMI_TOKEN"
_log = logging.getLogger("flexmpc.hmi")


def parse_bind(text: str, option: str = "--hmi") -> tuple[str, int]:
    """``[HOST:]PORT`` to ``(host, port)``; the host defaults to 127.0.0.1."""
    host, _, port_s = str(text).rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_s)
    except ValueError:
        raise InputError(f"{option} {text!r} must be [HOST:]PORT, e.g. 8050 or 0.0.0.0:8050") from None
    check_port(port, option)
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
        return True
    if not is_loopback(host) and not insecure_http:
        raise InputError(
            f"the HMI bound to {host!r} (not loopback) serves HTTPS: give --hmi-cert and --hmi-key "
            "(`flexmpc certs --out pki --name hmi --host HOST`), or --insecure-http"
        )
    return False


@dataclass
class HmiProcess:
    """The running HMI process.

    Attributes
    ----------
    process : multiprocessing.Process
    url : str
        The page's address with the token.
    port : int
        The bound port.
    """

    process: mp.process.BaseProcess
    url: str
    port: int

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
        The address cannot be bound (in use, not an address of this machine) or the
        certificate is refused.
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
    url = f"{scheme}://{host}:{port.value}/?token={config.token}"
    return HmiProcess(proc, url, int(port.value))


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

    from aiohttp import web

    from flexmpc.hmi.server import HmiConfig, HmiServer

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle
    ordinary_scheduling()
    logging.basicConfig(level=logging.WARNING)

    async def main() -> None:
        cfg = HmiConfig.from_json(config_json)
        try:
            ssl_ctx = _ssl_context(cfg.cert_path, cfg.key_path) if cfg.cert_path else None
            server = HmiServer(cfg)
            runner = web.AppRunner(server.app(), access_log=None, handle_signals=False)
            await runner.setup()
            site = web.TCPSite(runner, cfg.host, cfg.port, ssl_context=ssl_ctx, backlog=16)
            await site.start()
        except (OSError, ValueError) as exc:
            error.value = str(exc).encode()[:500]
            ready.set()
            return
        port.value = site._server.sockets[0].getsockname()[1]
        ready.set()
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        loop.add_signal_handler(signal.SIGTERM, stop.set)
        poll = runner.app["poll"]
        waiter = asyncio.create_task(stop.wait())
        await asyncio.wait({poll, waiter}, return_when=asyncio.FIRST_COMPLETED)
        await runner.cleanup()

    try:
        asyncio.run(main())
    except SystemExit:
        pass
