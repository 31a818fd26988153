"""The client side: an OPC UA machine (or ``flexmpc serve-twin``) as a runner ``Machine`` and as a
``Plant``.

The asyncua client runs on its own event loop in a background thread; each :meth:`read` and
:meth:`write` is one OPC UA request, bounded by ``timeout_s``.  Any failure (timeout, closed
socket, bad status) raises :class:`~flexmpc.runtime.machine.MachineConnectionError`, which the
runner answers by disarming and reconnecting.  Node names: :mod:`flexmpc.runtime.opcua_server`.

On a real-time machine the client is phase-locked to the machine's measurement counter: each
:meth:`OpcUaMachine.read` polls (one Read of the forces, ``MeasurementSeq`` and
``AppliedCommandSeq``) until the counter has advanced past the last reading returned, and reports
in :attr:`OpcUaMachine.read_phase_s` how long after the start of the read the new measurement
appeared, from which the runner moves its period onto the machine's (the command then reaches the
machine well before its next tick, every period: a fixed loop delay).  A subscription
(``subscribe=True``) samples the forces on a third timer and gives no such guarantee.

A command's write returns once the request is signed, encrypted and on the socket; the server's answer is awaited in the background (each answer's latency is kept in
:attr:`OpcUaMachine.ack_latencies_s`), and a refused or lost command raises at the next write.
So a period's deadline never waits for the server's round trip, and a server that stops
answering is still found within ``timeout_s``.  Lock-step machines wait for the answer (the
reading depends on it).
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import logging
import threading
import time
from urllib.parse import urlparse

import numpy as np

from flexmpc.errors import InputError
from flexmpc.runtime.machine import MachineConnectionError
from flexmpc.runtime.opcua_server import NAMESPACE_URI, OBJECT_NAME
from flexmpc.runtime.security import (
    ClientSecurity,
    application_uri_of,
    cert_date_problem,
    cert_der,
    cert_fingerprint,
    check_host_name,
)
from flexmpc.runtime.seq import SEQ_MODULUS, next_seq

__all__ = ["MachineSecurityError", "OpcUaMachine", "check_machine_url"]

_log = logging.getLogger("flexmpc.runtime.client")

#: Nodes read with the forces where the machine publishes them, and their key in :meth:`extras`.
_OPTIONAL_NODES = {"AppliedCommandSeq": "applied_command_seq", "Faults": "fault",
                   "WebSpeed_mm_per_s": "web_speed_mm_per_s", "WebTension_N": "web_tension_N"}
#: Pause between two polls of a phase-locked read that found no new measurement, s.
POLL_GAP_S = 2e-4
#: A phase-locked read waits for a new measurement at most this share of the period.
MAX_WAIT_SHARE = 0.6


class MachineSecurityError(MachineConnectionError):
    """The machine is not the one this client trusts (a wrong server certificate)."""


def check_machine_url(url: str) -> str:
    """Refuse anything but ``opc.tcp://HOST:PORT``."""
    try:
        p = urlparse(url)
        hostname = p.hostname
    except ValueError:
        raise InputError(f"url must be opc.tcp://HOST:PORT, got {url!r}", param="url") from None
    if p.scheme != "opc.tcp" or not hostname or p.path not in ("", "/") or p.query or p.username:
        raise InputError(f"url must be opc.tcp://HOST:PORT, got {url!r}", param="url")
        raise InputError(f"url must be opc.tcp://HOST:PORT, got {url!r}", param="url")
    check_host_name(hostname, "url")
    try:
        port = p.port
    except ValueError:
        port = None
    if not port:
        raise InputError(f"url {url!r} needs a port in [1, 65535], e.g. opc.tcp://127.0.0.1:4840",
                         param="url")
    return url


class _Latest:
    """asyncua subscription handler: keeps the latest value of each node."""

    def __init__(self, store: dict) -> None:
        self.store = store

    def datachange_notification(self, node, val, data) -> None:
        self.store[node.nodeid] = val

    def status_change_notification(self, status) -> None:
        _log.warning("subscription status: %s", status)


class OpcUaMachine:
    """A machine behind OPC UA.

    Parameters
    ----------
    url : str
        ``opc.tcp://HOST:PORT``.
    security : ClientSecurity
    timeout_s : float
        Bound on each request and on connecting, s.
    subscribe : bool
        On a real-time machine, receive the forces by a subscription at the control period (no
        request per read: :meth:`read` returns the latest notification, on the subscription's
        own timer: the loop delay then varies) instead of the phase-locked poll (default);
        lock-step machines are always polled (the reading is ready when the write returns).
    pipeline_writes : bool
        On a real-time machine, return from :meth:`write` once the request is sent and check
        the server's answer in the background (module notes); ``False``: wait for it.

    Attributes
    ----------
    ack_latencies_s : collections.deque of float
        Time from sending each pipelined command to the server's answer, s (the latest 100,000).
    late_acks : int
        Pipelined commands whose answer came more than one control period after they were sent.
    read_phase_s : float or None
        Phase-locked reads: how long after the start of the last :meth:`read` the new
        measurement appeared (the start of the poll that found it), s; ``None`` when the first
        poll already found it (the read began after the machine's tick, by an unknown time).
    read_polls : int
        Polls the last read took.

    Notes
    -----
    ``control_period_s`` and ``input_limits_V`` come from the machine: they are NaN until
    :meth:`connect`.  As a ``Plant`` (``reset``/``step``) it suits lock-step servers, where each
    write steps the machine once.
    """
    input_names = ("u_inner_V", "u_outer_V")
    output_names = ("force_inner_N", "force_outer_N")

    def __init__(self, url: str, *, security: ClientSecurity, timeout_s: float = 1.0,
                 subscribe: bool = False, pipeline_writes: bool = True) -> None:
        self.url = check_machine_url(url)
        self.read_phase_s: float | None = None
        self.read_polls = 0
        self._mseq_returned: int | None = None
        self.subscribe = bool(subscribe)
        self.pipeline_writes = bool(pipeline_writes)
        self.ack_latencies_s: collections.deque[float] = collections.deque(maxlen=100_000)
        self.late_acks = 0
        self._in_flight: dict = {}  # task -> time sent (perf_counter), on the loop's thread
        self._write_failure: str | None = None
        self.subscribed = False
        self._latest: dict = {}
        self.security = security
        self.timeout_s = float(timeout_s)
        self.control_period_s = float("nan")
        self.input_limits_V = np.full((2, 2), np.nan)
        self.mode = ""
        self._client = None
        self._nodes: dict = {}
        self._seq = 0
        self._applied = np.full(2, np.nan)
        self._read_nodes: list = []
        self._optional: list[str] = []
        self._extras: dict = {}
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="flexmpc-opcua", daemon=True)
        self._thread.start()

    # --------------------------------------------------------------------------- plumbing
    def _run(self, coro, timeout_s: float | None = None):
        fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return fut.result(timeout_s if timeout_s is not None else self.timeout_s)
        except concurrent.futures.TimeoutError:
            fut.cancel()
            raise MachineConnectionError(f"{self.url}: no answer within {self.timeout_s} s") from None
        except MachineConnectionError:
            raise
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - every transport failure means the link is lost
            raise MachineConnectionError(f"{self.url}: {type(exc).__name__}: {exc}") from exc

    async def _connect(self) -> np.ndarray:
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import (
            Client,
            ua,
        )
        from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

        sec = self.security
        client = Client(self.url, timeout=self.timeout_s)
        if not sec.insecure:
            await self._check_server_pin()
            client.application_uri = application_uri_of(sec.cert_path)
            await client.set_security(
                SecurityPolicyBasic256Sha256,
                certificate=str(sec.cert_path),
                private_key=str(sec.key_path),
                server_certificate=str(sec.server_cert_path) if sec.server_cert_path else None,
                mode=ua.MessageSecurityMode.SignAndEncrypt,
            )
        if sec.user is not None:
            client.set_user(sec.user)
            client.set_password(sec.password or "")
        await client.connect()
        try:
            idx = await client.get_namespace_index(NAMESPACE_URI)
            obj = await client.nodes.objects.get_child([f"{idx}:{OBJECT_NAME}"])
            names = (
                "CommandVoltage_V", "CommandSeq", "Force_N", "MeasurementSeq", "AppliedCommand_V",
                "Heartbeat", "Status", "Mode", "ControlPeriod_s", "InputLimits_V",
            )
            nodes = {n: await obj.get_child([f"{idx}:{n}"]) for n in names}
            for n in _OPTIONAL_NODES:  # a machine may not publish these
                try:
                    node = await obj.get_child([f"{idx}:{n}"])
                    await node.read_value()
                except Exception:  # noqa: BLE001 - absent: not read
                    continue
                nodes[n] = node
            self._read_nodes = [nodes["Force_N"], nodes["MeasurementSeq"]] + [
                nodes[n] for n in _OPTIONAL_NODES if n in nodes
            ]
            self._optional = [n for n in _OPTIONAL_NODES if n in nodes]
            period, limits, mode, seq, applied = await client.read_values(
                [nodes["ControlPeriod_s"], nodes["InputLimits_V"], nodes["Mode"],
                 nodes["CommandSeq"], nodes["AppliedCommand_V"]]
            )
        except BaseException:
            await client.disconnect()
            raise
        self.subscribed = False
        if self.subscribe and str(mode) == "realtime":
            try:
                self._latest = {}
                sub = await client.create_subscription(
                    max(1.0, 1e3 * float(period)), _Latest(self._latest))
                await sub.subscribe_data_change(self._read_nodes)
                self.subscribed = True
            except Exception as exc:  # noqa: BLE001 - polling works everywhere
                _log.warning("subscription refused (%s); polling the forces", exc)
        self._client = client
        self._nodes = nodes
        self.control_period_s = float(period)
        self.input_limits_V = np.asarray(limits, dtype=float).reshape(2, 2)
        self.mode = str(mode)
        # go on from the machine's counter (it takes only counters ahead of it, RFC 1982)
        self._seq = int(seq) % SEQ_MODULUS
        self._mseq_returned = None
        self._applied = np.asarray(applied, dtype=float)
        return self._applied.copy()

    async def _check_server_pin(self) -> None:
        """Refuse a server whose certificate is not the pinned one, before any login is sent.

        The endpoint list (readable without security, as OPC UA allows) carries the server's
        certificate; comparing it with the pin turns a wrong pin into a clear error instead of
        a secure channel that never answers.
        """
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import (
            Client,
            ua,
        )
        from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

        pinned = cert_der(self.security.server_cert_path)
        probe = Client(self.url, timeout=self.timeout_s)
        endpoints = await probe.connect_and_get_server_endpoints()
        offered = [
            ep for ep in endpoints
            if ep.SecurityPolicyUri == SecurityPolicyBasic256Sha256.URI
            and ep.SecurityMode == ua.MessageSecurityMode.SignAndEncrypt
        ]
        if not offered:
            raise MachineSecurityError(
                f"{self.url}: the server offers no Basic256Sha256 Sign&Encrypt endpoint"
            )
        presented = bytes(offered[0].ServerCertificate or b"")
        if (why := cert_date_problem(pinned, what="the server's certificate")) is not None:
            raise MachineSecurityError(f"{self.url}: {why}; refusing to log in")
        if not presented.startswith(pinned):
            raise MachineSecurityError(
                f"{self.url}: the server presents certificate SHA-256 "
                f"{cert_fingerprint(presented[: len(pinned)] or presented)}, not the pinned "
                f"server certificate {str(self.security.server_cert_path)!r} (SHA-256 "
                f"{cert_fingerprint(pinned)}); refusing to log in"
            )

    async def _disconnect(self) -> None:
        pending = list(self._in_flight)
        if pending and self._client is not None:
            # the last commands (a lift-off's retract) are answered before the session closes
            await asyncio.wait(pending, timeout=self.timeout_s)
        for task in list(self._in_flight):
            task.cancel()
        self._in_flight.clear()
        self._write_failure = None
        client, self._client = self._client, None
        if client is not None:
            try:
                await asyncio.wait_for(client.disconnect(), timeout=self.timeout_s)
            except Exception:  # noqa: BLE001 - the link may already be gone
                try:
                    client.disconnect_socket()
                except Exception:  # noqa: BLE001
                    pass

    async def _read(self) -> tuple[np.ndarray, int]:
        if self._client is None:
            raise MachineConnectionError(f"{self.url}: not connected")
        values = await self._client.read_values(self._read_nodes)
        return self._take(values)

    async def _read_fresh(self) -> tuple[np.ndarray, int]:
        """Phase-locked read: poll until the measurement counter has advanced past the last
        reading returned (at most ``MAX_WAIT_SHARE`` of the period; a stalled machine's stale
        reading is then returned, and the supervisor counts it)."""
        t_start = time.perf_counter()
        y, mseq = await self._read()
        polls, phase = 1, None
        wait_s = MAX_WAIT_SHARE * self.control_period_s
        while mseq == self._mseq_returned and time.perf_counter() - t_start < wait_s:
            await asyncio.sleep(POLL_GAP_S)
            t_poll = time.perf_counter()
            y, mseq = await self._read()
            polls += 1
            if mseq != self._mseq_returned:
                phase = t_poll - t_start
        self.read_polls, self.read_phase_s = polls, phase
        self._mseq_returned = mseq
        return y, mseq

    def _take(self, values) -> tuple[np.ndarray, int]:
        y, mseq = values[0], values[1]
        extras: dict = {}
        for name, v in zip(self._optional, values[2:], strict=True):
            key = _OPTIONAL_NODES[name]
            extras[key] = (str(v) if name == "Faults" else int(v) if name == "AppliedCommandSeq"
                           else float(v))
        self._extras = extras
        return np.asarray(y, dtype=float), int(mseq)

    async def _write(self, u: np.ndarray, seq: int) -> None:
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import ua

        if self._client is None:
            raise MachineConnectionError(f"{self.url}: not connected")
        n = self._nodes
        await self._client.write_values(
            [n["CommandVoltage_V"], n["CommandSeq"]],
            [ua.Variant([float(u[0]), float(u[1])], ua.VariantType.Double),
             ua.Variant(seq % SEQ_MODULUS, ua.VariantType.UInt32)],
        )

    async def _send_write(self, u: np.ndarray, seq: int) -> None:
        """Send a command and return once it is on the socket; its answer is checked by
        :meth:`_answered` (pipelined writes)."""
        # lazy: asyncua is slow to import; only the OPC UA path needs it
        from asyncua import ua

        if self._client is None:
            raise MachineConnectionError(f"{self.url}: not connected")
        n = self._nodes
        task = asyncio.ensure_future(self._client.write_values(
            [n["CommandVoltage_V"], n["CommandSeq"]],
            [ua.Variant([float(u[0]), float(u[1])], ua.VariantType.Double),
             ua.Variant(seq % SEQ_MODULUS, ua.VariantType.UInt32)],
        ))
        self._in_flight[task] = time.perf_counter()
        task.add_done_callback(self._answered)
        # one turn of the loop: the task encodes, signs, encrypts and sends the request (it
        # suspends only to wait for the answer)
        await asyncio.sleep(0)

    def _answered(self, task: asyncio.Future) -> None:
        sent = self._in_flight.pop(task, None)
        if task.cancelled() or sent is None:
            return
        latency = time.perf_counter() - sent
        self.ack_latencies_s.append(latency)
        if latency > self.control_period_s:
            self.late_acks += 1
        exc = task.exception()
        if exc is not None and self._write_failure is None:
            self._write_failure = f"{type(exc).__name__}: {exc}"

    def _check_writes(self) -> None:
        """Raise for a pipelined command the server refused, or has not answered within
        ``timeout_s``."""
        failure = self._write_failure
        if failure is not None:
            self._write_failure = None
            raise MachineConnectionError(f"{self.url}: a command was not accepted: {failure}")
        sent = list(self._in_flight.values())
        if sent and time.perf_counter() - min(sent) > self.timeout_s:
            raise MachineConnectionError(
                f"{self.url}: no answer to a command within {self.timeout_s} s")

    async def _status(self) -> dict:
        if self._client is None:
            raise MachineConnectionError(f"{self.url}: not connected")
        n = self._nodes
        status, applied, beat, mode = await self._client.read_values(
            [n["Status"], n["AppliedCommand_V"], n["Heartbeat"], n["Mode"]]
        )
        return {"status": str(status), "applied_command_V": list(applied), "heartbeat": int(beat),
                "mode": str(mode)}

    def status(self) -> dict:
        """The machine's ``Status``, ``AppliedCommand_V``, ``Heartbeat`` and ``Mode``."""
        return self._run(self._status())

    # ------------------------------------------------------------------------------ Machine
    @property
    def initial_command_V(self) -> np.ndarray:
        """The command the machine applied when last (re)connected, V."""
        return self._applied.copy()

    def connect(self) -> np.ndarray:
        """Connect (no-op when connected); return the command the machine applies, V."""
        if self._client is not None:
            return self._applied.copy()
        return self._run(self._connect(), 4 * self.timeout_s + 5.0)

    def reconnect(self) -> np.ndarray:
        """Drop the old session and connect again."""
        return self.reconnect_within(4 * self.timeout_s + 5.0)

    def reconnect_within(self, timeout_s: float) -> np.ndarray:
        """Drop the old session and connect again, all within ``timeout_s`` (the run's time
        left)."""
        t = max(0.05, float(timeout_s))
        self._run(self._disconnect(), min(2 * self.timeout_s + 1.0, t))
        return self._run(self._connect(), min(4 * self.timeout_s + 5.0, t))

    def extras(self) -> dict:
        """What the machine reported with the last forces: ``fault``, ``web_speed_mm_per_s``,
        ``web_tension_N``, ``applied_command_seq`` (those it publishes), and ``command_seq``,
        the counter of the last command sent."""
        return {**self._extras, "command_seq": self._seq}

    @property
    def phase_locked(self) -> bool:
        """Whether :meth:`read` is phase-locked to the machine's counter (a real-time machine,
        polled)."""
        return self.mode == "realtime" and not self.subscribed

    def read(self) -> tuple[np.ndarray, int]:
        """Latest forces, N, and the measurement counter (phase-locked poll, a subscription's
        latest notification, or one read on a lock-step machine)."""
        if self.subscribed and self._client is not None:
            latest = self._latest
            values = [latest.get(n.nodeid) for n in self._read_nodes]
            if all(v is not None for v in values):
                return self._take(values)
        if self.phase_locked:
            return self._run(self._read_fresh())
        return self._run(self._read())

    def write(self, u_V: np.ndarray) -> None:
        """Send a command (with the next command counter); on a real-time machine with
        ``pipeline_writes``, return once it is sent (the answer is checked at the next write)."""
        u = np.asarray(u_V, dtype=float).reshape(2)
        self._seq = next_seq(self._seq)
        if self.pipeline_writes and self.mode == "realtime":
            self._check_writes()
            self._run(self._send_write(u, self._seq))
        else:
            self._run(self._write(u, self._seq))

    def close(self) -> None:
        """Disconnect and stop the client's event loop."""
        try:
            self._run(self._disconnect(), 2 * self.timeout_s + 1.0)
        except MachineConnectionError:
            pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)
        if not self._thread.is_alive():
            self._loop.close()

    # -------------------------------------------------------------------------------- Plant
    def reset(self, *, seed: int | None = None, u0_V: np.ndarray | None = None) -> np.ndarray:
        """Plant protocol: connect and return the current reading (a machine cannot be reset)."""
        self.connect()
        return self.read()[0]

    def step(self, u: np.ndarray) -> np.ndarray:
        """Plant protocol: send ``u``, return the reading after it (lock-step servers)."""
        self.write(u)
        return self.read()[0]
