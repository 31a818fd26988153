"""``flexmpc serve-twin``: the digital twin published as an OPC UA machine.

Address space (namespace ``urn:flexmpc:machine``), under ``Objects/FlexurePrinter``:
=====================  ==========  ======  ===================================================
node                   type        access  meaning
=====================  ==========  ======  ===================================================
``CommandVoltage_V``   Double[2]   write   command (inner, outer), V
``CommandSeq``         UInt32      write   the client's command counter (written with it)
``Force_N``            Double[2]   read    load-cell forces (inner, outer), N
``MeasurementSeq``     UInt32      read    advances with each new measurement
``AppliedCommandSeq``  UInt32      read    ``CommandSeq`` of the command the tick that made
                                           ``Force_N`` applied (0: none yet)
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

A command is taken only when its ``CommandSeq`` is ahead of the last one taken in serial-number
arithmetic (RFC 1982, :mod:`flexmpc.runtime.seq`): an older or repeated counter is refused
(``Status``), so a late or replayed command is never applied.  ``AppliedCommandSeq`` follows each
command through the server's extra delay line (``extra_delay_periods``, for tests and what-ifs)
and the twin's own I/O delay, so a client reads with every measurement which of its commands
that measurement shows: the loop delay, measured every period.

The real-time loop keeps the garbage collector out of its ticks (a young-generation pass after
each publish, none inside a tick) and keeps the tick statistics (:attr:`TwinServer.tick_stats`):
a tick more than 30 ms late is logged with the collections that ran since the last one.
"""

from __future__ import annotations

import asyncio
import collections
import gc
import hmac
import logging
import math
import signal
import time
from dataclasses import dataclass

import numpy as np

from flexmpc._validate import check_int
from flexmpc.errors import InputError
from flexmpc.runtime.realtime import gc_out_of_the_period
from flexmpc.runtime.security import (
    ServerSecurity,
    application_uri_of,
    cert_date_problem,
    cert_der,
    check_host_name,
    uris_of,
)
from flexmpc.runtime.seq import serial_ahead
from flexmpc.runtime.supervisor import DEFAULT_RETRACT_V

__all__ = ["NAMESPACE_URI", "OBJECT_NAME", "TwinServer", "serve_twin"]

NAMESPACE_URI = "urn:flexmpc:machine"
OBJECT_NAME = "FlexurePrinter"

_log = logging.getLogger("flexmpc.runtime.server")

#: A real-time tick later than this is a stall: logged, with the collections since the last one.
STALL_MS = 30.0
#: The largest extra delay ``serve-twin --extra-delay-periods`` adds, periods.
MAX_EXTRA_DELAY_PERIODS = 10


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
    applied_seq: object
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
    extra_delay_periods : int
        Periods by which the server delays every command before the twin gets it, on top of
        the twin's own delay (0 to 10; tests and what-ifs of a slower link).

    Attributes
    ----------
    steps : int
        Twin periods stepped.
    tick_stats : dict
        Real-time mode: ``ticks``, ``late_ticks`` (more than ``STALL_MS`` late), ``max_late_ms``,
        ``dropped_ticks`` (periods lost to a late tick, never burst), ``gc_ms_max`` (the longest
        collection seen).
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
        extra_delay_periods: int = 0,
    ) -> None:
        _check_host_port(host, port)
        check_int("extra_delay_periods", extra_delay_periods, 0, MAX_EXTRA_DELAY_PERIODS)
        self.extra_delay_periods = int(extra_delay_periods)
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
        self._seq_seen = 0  # CommandSeq of the last command taken
        self._seq_looked = 0  # the last CommandSeq value looked at (taken or refused)
        self._u_seq = 0  # CommandSeq of self._u
        self._applied_seq = 0
        self._lines_reset()
        self.tick_stats = {"ticks": 0, "late_ticks": 0, "max_late_ms": 0.0, "dropped_ticks": 0,
                           "gc_ms_max": 0.0}
        self._gc_ms: list[float] = []
        self._gc_t0 = 0.0
        self._mseq = 0
        self._beat = 0
        self._since_command = 0
        self._status = "ok"
        self._step_lock = asyncio.Lock()

    def _lines_reset(self) -> None:
        """The delay lines at rest: the start command, no client command applied yet."""
        # the twin's own I/O delay: its loop delay less the period every command takes
        d = int(getattr(getattr(self.twin, "params", None), "loop_delay_periods", 1) or 1)
        own = d - 1
        self._extra_line = collections.deque(
            [(self._u.copy(), 0)] * self.extra_delay_periods)
        self._own_line = collections.deque([0] * own)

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
        self._lines_reset()

        async def var(name, value, vtype):
            return await obj.add_variable(idx, name, ua.Variant(value, vtype))

        d, u32, s = ua.VariantType.Double, ua.VariantType.UInt32, ua.VariantType.String
        nodes = _Nodes(
            command=await var("CommandVoltage_V", [float(v) for v in self._u], d),
            command_seq=await var("CommandSeq", 0, u32),
            force=await var("Force_N", [float(v) for v in y0], d),
            measurement_seq=await var("MeasurementSeq", 0, u32),
            applied_seq=await var("AppliedCommandSeq", 0, u32),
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

    async def _take_new_command(self) -> bool:
        """Look at ``CommandSeq``: a counter ahead of the last one taken brings a new command
        (taken if it is two finite voltages, clipped to the limits); an older or repeated one
        is refused, and the node set back to the last counter taken (so a client that reads it
        to go on, after a reconnect, goes on from there).  Whether a new command was taken."""
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import ua

        seq = int(self._read(self._nodes.command_seq))
        if seq == self._seq_looked:
            return False
        if not serial_ahead(seq, self._seq_seen):
            self._status = (f"rejected: CommandSeq {seq} does not advance on {self._seq_seen} "
                            "(RFC 1982 serial order)")
            _log.warning("%s", self._status)
            self._seq_looked = self._seq_seen
            await self._write(self._nodes.command_seq, self._seq_seen % 2**32,
                              ua.VariantType.UInt32)
            return False
        self._seq_looked = seq
        self._seq_seen = seq
        if self._accept(self._read(self._nodes.command)):
            self._u_seq = seq
            return True
        return False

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
        """One twin period under the current command (after the extra delay line), the web
        profile applied first; ``AppliedCommandSeq`` follows the command through the twin's own
        delay."""
        if self.web_profile is not None:
            self.web_profile.apply(self.twin, self.steps * self.period_s)
        u, seq = self._u, self._u_seq
        if self._extra_line:
            self._extra_line.append((self._u.copy(), self._u_seq))
            u, seq = self._extra_line.popleft()
        if self._own_line:
            self._own_line.append(seq)
            seq = self._own_line.popleft()
        self._y = np.asarray(self.twin.step(u), dtype=float)
        self._applied_seq = seq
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
        # before the counter: a client that sees the new counter sees what it shows
        await self._write(n.applied_seq, self._applied_seq % 2**32, ua.VariantType.UInt32)
        await self._write(n.measurement_seq, self._mseq % 2**32, ua.VariantType.UInt32)
        await self._write(n.heartbeat, self._beat % 2**32, ua.VariantType.UInt32)
        await self._write(n.status, self._status, ua.VariantType.String)

    async def _step_from_command(self) -> None:
        # before the lock: the refusal's own write-back of CommandSeq calls this again,
        # inside the first call, and must return at once
        if self._seq_looked == int(self._read(self._nodes.command_seq)):
            return
        async with self._step_lock:
            if await self._take_new_command():
                self._step_twin()
                self._mseq = self._seq_seen
                self._beat += 1
            await self._publish()

    async def _heartbeat_loop(self, stop: asyncio.Event, duration_s: float | None) -> None:
        t_end = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            try:
                await asyncio.wait_for(stop.wait(), timeout=0.1)
            except TimeoutError:
                pass

    def _on_gc(self, phase: str, info: dict) -> None:
        """``gc.callbacks`` hook: the duration of each collection, ms (the stall trace)."""
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        else:
            ms = 1e3 * (time.perf_counter() - self._gc_t0)
            self._gc_ms.append(ms)
            self.tick_stats["gc_ms_max"] = max(self.tick_stats["gc_ms_max"], ms)

    async def _realtime_loop(self, stop: asyncio.Event, duration_s: float | None) -> None:
        gc.callbacks.append(self._on_gc)
        try:
            with gc_out_of_the_period() as collect:
                await self._realtime_ticks(stop, duration_s, collect)
        finally:
            gc.callbacks.remove(self._on_gc)
        st = self.tick_stats
        _log.info("real-time ticks: %d, %d more than %g ms late (max %.1f ms), %d dropped; "
                  "longest collection %.1f ms", st["ticks"], st["late_ticks"], STALL_MS,
                  st["max_late_ms"], st["dropped_ticks"], st["gc_ms_max"])

    async def _realtime_ticks(self, stop: asyncio.Event, duration_s: float | None,
                              collect) -> None:
        T = self.period_s
        t0 = time.monotonic()
        k = 0
        n = None if duration_s is None else int(math.ceil(duration_s / T))
        st = self.tick_stats
        st.setdefault("stalls", [])
        self._gc_ms.clear()  # the full collection on entering is before the first tick
        last_wall, last_cpu = time.monotonic(), time.thread_time()
        while not stop.is_set() and (n is None or k < n):
            k += 1
            delay = t0 + k * T - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            now, cpu = time.monotonic(), time.thread_time()
            late_ms = 1e3 * (now - (t0 + k * T))
            st["ticks"] += 1
            st["max_late_ms"] = max(st["max_late_ms"], late_ms)
            if late_ms > STALL_MS:
                # the trace that names a stall's cause: the server's own work (its thread ran
                # for most of the gap), a collection, or the OS running something else
                gap_ms, ran_ms = 1e3 * (now - last_wall), 1e3 * (cpu - last_cpu)
                cause = ("collection" if sum(self._gc_ms) > 0.5 * late_ms else
                         "own work" if ran_ms > 0.5 * gap_ms else "not scheduled (preempted)")
                st["late_ticks"] += 1
                if len(st["stalls"]) < 100:
                    st["stalls"].append({"tick": k, "late_ms": round(late_ms, 2),
                                         "gap_ms": round(gap_ms, 2), "ran_ms": round(ran_ms, 2),
                                         "gc_ms": round(sum(self._gc_ms), 2), "cause": cause})
                _log.warning("tick %d was %.1f ms late: %s (the server thread ran %.1f of the "
                             "%.1f ms since the last tick; collections %s ms)", k, late_ms, cause,
                             ran_ms, gap_ms, [round(v, 1) for v in self._gc_ms] or "none")
            self._gc_ms.clear()
            last_wall, last_cpu = now, cpu
            if late_ms > 1e3 * T:  # fell behind: drop lost periods instead of bursting
                lost = int(late_ms // (1e3 * T))
                k += lost
                st["dropped_ticks"] += lost
            if await self._take_new_command():
                self._since_command = 0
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
            if k % 50 == 0:  # after the publish, in the tick's slack
                if k % 1000 == 0:
                    gc.collect(1)
                else:
                    collect()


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
