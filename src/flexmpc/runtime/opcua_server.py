"""``flexmpc serve-twin``: the digital twin published as an OPC UA machine.

Address space (namespace ``urn:flexmpc:machine``), under ``Objects/FlexurePrinter``:
=====================  ==========  ======  ===================================================
node                   type        access  meaning
=====================  ==========  ======  ===================================================
``CommandVoltage_V``   Double[2]   write   command (inner, outer), V
``CommandSeq``         UInt32      write   the client's command counter (written with it)
``Force_N``            Double[2]   read    load-cell forces (inner, outer), N
``MeasurementSeq``     UInt32      read    advances with each new measurement
``AppliedCommand_V``   Double[2]   read    the command the machine applies now, V
``Heartbeat``          UInt32      read    advances every period while the server lives
``Status``             String      read    ``ok``, ``watchdog: retracting``, ``rejected: ...``
``Mode``               String      read    ``realtime`` or ``lockstep``
``ControlPeriod_s``    Double      read    control period, s
``InputLimits_V``      Double[4]   read    inner min, inner max, outer min, outer max, V
``Faults``             String      read    the machine's faults, comma-separated (``stroke_limit``)
``WebSpeed_mm_per_s``  Double      read    web speed now, mm/s
``WebTension_N``       Double      read    web tension now, N
=====================  ==========  ======  ===================================================

A web profile (:class:`~flexmpc.runtime.web_profile.WebProfile`) moves the twin's web speed and
tension set points with the twin's time; ``start_V`` starts the twin at another command than its
initial one (the retract command: the roller off the web, as a real machine starts).

In ``realtime`` mode the twin steps every period on absolute deadlines with the latest command;
when no new command has come for ``watchdog_periods`` periods it ramps to the retract command by
itself.  In ``lockstep`` mode (for tests) it steps once per new ``CommandSeq``, inside the write,
so the measurement is ready when the write returns.
"""

from __future__ import annotations

import asyncio
import hmac
import logging
import math
import signal
import time
from dataclasses import dataclass

import numpy as np

from flexmpc.errors import InputError
from flexmpc.runtime.security import (
    ServerSecurity,
    application_uri_of,
    cert_date_problem,
    cert_der,
    check_host_name,
    uris_of,
)
from flexmpc.runtime.supervisor import DEFAULT_RETRACT_V

__all__ = ["NAMESPACE_URI", "OBJECT_NAME", "TwinServer", "serve_twin"]

NAMESPACE_URI = "urn:flexmpc:machine"
OBJECT_NAME = "FlexurePrinter"

_log = logging.getLogger("flexmpc.runtime.server")


def _check_host_port(host: str, port: int) -> None:
    check_host_name(host, "host")
    if isinstance(port, bool) or not (isinstance(port, int) and 0 < port < 65536):
        raise InputError(f"port must be in [1, 65535], got {port!r}", param="port")


class _Users:
    """asyncua user manager: only the configured users (or anyone, where none are)."""
    def __init__(self, users: dict | None) -> None:
        self._users = dict(users or {})

    def get_user(self, iserver, username=None, password=None, certificate=None):
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua.crypto.permission_rules import (
            User,
            UserRole,
        )

        if not self._users:
            return User(role=UserRole.User)
        if username is None or password is None or username not in self._users:
            return None
        given = password if isinstance(password, bytes) else str(password).encode()
        if hmac.compare_digest(given, str(self._users[username]).encode()):
            return User(role=UserRole.User, name=username)
        return None


def _client_validator(sec: ServerSecurity):
    """The check of each client certificate: trusted (if a list is given) and its URI its own.

    OPC UA Part 4 (CreateSession) asks a server to refuse a client whose ApplicationUri is not
    the URI in its certificate's subject alternative name.
    """
    trusted = {cert_der(p) for p in sec.trusted_client_certs}

    async def validate(cert, app_description) -> None:
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import ua

        # lazy: cryptography is slow to import; only certificates need it
        from asyncua.common.utils import ServiceError
        from cryptography.hazmat.primitives import serialization

        if trusted and cert.public_bytes(serialization.Encoding.DER) not in trusted:
            _log.warning("refused a client certificate that is not trusted")
            raise ServiceError(ua.StatusCodes.BadCertificateUntrusted)
        if (why := cert_date_problem(cert, what="client certificate")) is not None:
            _log.warning("refused a client: %s", why)
            raise ServiceError(ua.StatusCodes.BadCertificateTimeInvalid)
        uri = getattr(app_description, "ApplicationUri", None)
        if not uri or uri not in uris_of(cert):
            _log.warning("refused a client whose application URI %r is not its certificate's", uri)
            raise ServiceError(ua.StatusCodes.BadCertificateUriInvalid)

    return validate


@dataclass
class _Nodes:
    command: object
    command_seq: object
    force: object
    measurement_seq: object
    applied: object
    heartbeat: object
    status: object
    faults: object
    web_speed: object
    web_tension: object


class TwinServer:
    """The twin behind an asyncua server.

    Parameters
    ----------
    twin : FlexurePrinterTwin (or any Plant)
    host : str
        Bind address (default loopback only).
    port : int
    security : ServerSecurity
    lock_step : bool
        Step once per command (tests) instead of on the wall clock.
    watchdog_periods : int
        Real-time mode: periods without a new command before the server retracts by itself.
    retract_V : tuple of float
        The watchdog's retract command, V.
    seed : int, optional
        Seed of the twin's reset.
    web_profile : WebProfile, optional
        Web speed and tension set points over the twin's time.
    start_V : tuple of float, optional
        The command the twin starts at (default its ``initial_command_V``), V.

    Attributes
    ----------
    steps : int
        Twin periods stepped.
    record_commands : bool
        Keep every accepted command in ``commands_received`` (tests; off by default).
    commands_received : list of ndarray
        The commands accepted, as the client sent them (before clipping), V.
    """
    def __init__(
        self,
        twin,
        *,
        host: str = "127.0.0.1",
        port: int = 4840,
        security: ServerSecurity,
        lock_step: bool = False,
        watchdog_periods: int = 20,
        retract_V: tuple[float, float] = DEFAULT_RETRACT_V,
        seed: int | None = 0,
        web_profile=None,
        start_V: tuple[float, float] | None = None,
    ) -> None:
        _check_host_port(host, port)
        self.web_profile = web_profile
        if watchdog_periods < 1:
            raise InputError(f"watchdog_periods must be >= 1, got {watchdog_periods}",
                             param="watchdog_periods")
        self.twin = twin
        self.host, self.port = host, int(port)
        self.security = security
        self.lock_step = bool(lock_step)
        self.watchdog_periods = int(watchdog_periods)
        self.retract_V = np.asarray(retract_V, dtype=float)
        self.seed = seed
        self.period_s = float(twin.control_period_s)
        self.limits_V = np.asarray(twin.input_limits_V, dtype=float)
        self.max_watchdog_step_V = 20.0 * self.period_s
        self.steps = 0
        self.commands_received: list[np.ndarray] = []
        self.record_commands = False
        self._server = None
        self._nodes: _Nodes | None = None
        self._u = np.asarray(
            start_V if start_V is not None else
            getattr(twin, "initial_command_V", self.limits_V.mean(axis=1)), float
        )
        self._reset_kw = {} if start_V is None else {"u0_V": self._u.copy()}
        self._y = np.zeros(2)
        self._seq_seen = 0
        self._mseq = 0
        self._beat = 0
        self._since_command = 0
        self._status = "ok"
        self._step_lock = asyncio.Lock()

    @property
    def endpoint(self) -> str:
        """``opc.tcp://HOST:PORT``."""
        return f"opc.tcp://{self.host}:{self.port}"

    async def start(self) -> None:
        """Build the address space and listen."""
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import (
            Server,
            ua,
        )

        sec = self.security
        server = Server(user_manager=_Users(sec.users))
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name("flexmpc twin")
        if sec.insecure:
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
            tokens = [ua.UserNameIdentityToken] if sec.users else [ua.AnonymousIdentityToken]
        else:
            await server.load_certificate(str(sec.cert_path))
            await server.load_private_key(str(sec.key_path))
            await server.set_application_uri(application_uri_of(sec.cert_path))
            server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
            tokens = [ua.UserNameIdentityToken]
            server.set_certificate_validator(_client_validator(sec))
        server.set_identity_tokens(tokens)
        idx = await server.register_namespace(NAMESPACE_URI)
        obj = await server.nodes.objects.add_object(idx, OBJECT_NAME)
        self.twin.reset(seed=self.seed, **self._reset_kw)
        self.twin.step(self._u)  # compile the twin's kernel now, not inside a client's write
        y0 = np.asarray(self.twin.reset(seed=self.seed, **self._reset_kw), dtype=float)
        self._y = y0

        async def var(name, value, vtype):
            return await obj.add_variable(idx, name, ua.Variant(value, vtype))

        d, u32, s = ua.VariantType.Double, ua.VariantType.UInt32, ua.VariantType.String
        nodes = _Nodes(
            command=await var("CommandVoltage_V", [float(v) for v in self._u], d),
            command_seq=await var("CommandSeq", 0, u32),
            force=await var("Force_N", [float(v) for v in y0], d),
            measurement_seq=await var("MeasurementSeq", 0, u32),
            applied=await var("AppliedCommand_V", [float(v) for v in self._u], d),
            heartbeat=await var("Heartbeat", 0, u32),
            status=await var("Status", "ok", s),
            faults=await var("Faults", "", s),
            web_speed=await var("WebSpeed_mm_per_s", self._web()[0], d),
            web_tension=await var("WebTension_N", self._web()[1], d),
        )
        await nodes.command.set_writable()
        await nodes.command_seq.set_writable()
        await var("Mode", "lockstep" if self.lock_step else "realtime", s)
        await var("ControlPeriod_s", self.period_s, d)
        await var("InputLimits_V", [float(v) for v in self.limits_V.reshape(-1)], d)
        self._nodes = nodes
        if self.lock_step:
            async def on_seq(handle, value) -> None:
                await self._step_from_command()

            server.iserver.aspace.add_datachange_callback(
                nodes.command_seq.nodeid, ua.AttributeIds.Value, on_seq
            )
        await server.start()
        self._server = server
        _log.info("serving the twin at %s (%s)", self.endpoint, "lockstep" if self.lock_step else "realtime")

    async def stop(self) -> None:
        """Stop listening."""
        if self._server is not None:
            server, self._server = self._server, None
            await server.stop()

    async def run(self, stop: asyncio.Event | None = None, duration_s: float | None = None) -> None:
        """Start, serve until ``stop`` is set (or ``duration_s`` passed), stop."""
        stop = stop or asyncio.Event()
        if self._server is None:
            await self.start()
        try:
            if self.lock_step:
                await self._heartbeat_loop(stop, duration_s)
            else:
                await self._realtime_loop(stop, duration_s)
        finally:
            await self.stop()

    # ------------------------------------------------------------------------------ internals
    async def _write(self, node, value, vtype) -> None:
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import ua

        await self._server.write_attribute_value(node.nodeid, ua.DataValue(ua.Variant(value, vtype)))

    def _read(self, node):
        return self._server.iserver.read_attribute_value(node.nodeid).Value.Value

    def _accept(self, raw) -> bool:
        """Take a client's command if it is two finite voltages; clip it to the limits."""
        try:
            u = np.asarray(raw, dtype=float).reshape(2)
        except (TypeError, ValueError):
            self._status = "rejected: command is not two voltages"
            return False
        if not np.all(np.isfinite(u)):
            self._status = "rejected: command not finite"
            return False
        self._u = np.clip(u, self.limits_V[:, 0], self.limits_V[:, 1])
        if self.record_commands:
            self.commands_received.append(u.copy())
        self._status = "ok"
        return True

    def _web(self) -> tuple[float, float]:
        tw = self.twin
        return (float(getattr(tw, "web_speed_mm_per_s", float("nan"))),
                float(getattr(tw, "web_tension_N", float("nan"))))

    def _step_twin(self) -> None:
        """One twin period under the current command, the web profile applied first."""
        if self.web_profile is not None:
            self.web_profile.apply(self.twin, self.steps * self.period_s)
        self._y = np.asarray(self.twin.step(self._u), dtype=float)
        self.steps += 1

    async def _publish(self) -> None:
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import ua

        n = self._nodes
        d = ua.VariantType.Double
        speed, tension = self._web()
        await self._write(n.web_speed, speed, d)
        await self._write(n.web_tension, tension, d)
        await self._write(n.faults, ", ".join(getattr(self.twin, "faults", ())),
                          ua.VariantType.String)
        await self._write(n.force, [float(v) for v in self._y], d)
        await self._write(n.applied, [float(v) for v in self._u], d)
        await self._write(n.measurement_seq, self._mseq % 2**32, ua.VariantType.UInt32)
        await self._write(n.heartbeat, self._beat % 2**32, ua.VariantType.UInt32)
        await self._write(n.status, self._status, ua.VariantType.String)

    async def _step_from_command(self) -> None:
        async with self._step_lock:
            seq = int(self._read(self._nodes.command_seq))
            if seq == self._seq_seen:
                return
            self._seq_seen = seq
            if self._accept(self._read(self._nodes.command)):
                self._step_twin()
                self._mseq = seq
                self._beat += 1
            await self._publish()

    async def _heartbeat_loop(self, stop: asyncio.Event, duration_s: float | None) -> None:
        t_end = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            try:
                await asyncio.wait_for(stop.wait(), timeout=0.1)
            except TimeoutError:
                pass

    async def _realtime_loop(self, stop: asyncio.Event, duration_s: float | None) -> None:
        T = self.period_s
        t0 = time.monotonic()
        k = 0
        n = None if duration_s is None else int(math.ceil(duration_s / T))
        while not stop.is_set() and (n is None or k < n):
            k += 1
            delay = t0 + k * T - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            elif delay < -T:  # fell behind: drop lost periods instead of bursting
                k += int(-delay // T)
            seq = int(self._read(self._nodes.command_seq))
            if seq != self._seq_seen:
                self._seq_seen = seq
                self._since_command = 0
                self._accept(self._read(self._nodes.command))
            else:
                self._since_command += 1
                if self._since_command >= self.watchdog_periods:
                    step = self.max_watchdog_step_V
                    self._u = np.clip(self.retract_V, self._u - step, self._u + step)
                    self._status = "watchdog: retracting"
            self._step_twin()
            self._mseq += 1
            self._beat += 1
            await self._publish()


def serve_twin(server: TwinServer, duration_s: float | None = None, announce=None) -> None:
    """Serve until SIGINT/SIGTERM (or ``duration_s``); blocking.

    Parameters
    ----------
    server : TwinServer
    duration_s : float, optional
    announce : callable, optional
        Called with one line once the server listens.
    """
    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await server.start()
        if announce is not None:
            announce(f"serving the twin at {server.endpoint}")
        await server.run(stop, duration_s)

    asyncio.run(main())
