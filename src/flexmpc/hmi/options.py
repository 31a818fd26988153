"""The HMI's options for one run, checked before anything connects, and starting it beside the loop."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexmpc.errors import InputError
from flexmpc.hmi.process import check_port, check_tls, resolve_token
from flexmpc.runtime.security import check_host_name

__all__ = ["HmiOptions", "model_info", "default_setpoint_range_N"]


def model_info(path: Path | None, net) -> dict:
    """What the page shows about the model: file, box (command range), force range, and the
    chain its file records (loop delay, dominant lag, sensor filter and its source)."""
    if net is None or getattr(net, "scaler_", None) is None:
        return {"file": str(path) if path else None}
    # lazy: the HMI process imports this module and needs no identification code
    from flexmpc.runtime.model_file import model_chain

    s = net.scaler_
    return {
        "file": str(path) if path else None,
        "box_V": [[float(s.u_min_[c]), float(s.u_max_[c])] for c in range(2)],
        "force_range_N": [[float(s.y_min_[c]), float(s.y_max_[c])] for c in range(2)],
        "chain": model_chain(net),
    }


def default_setpoint_range_N(net) -> tuple[float, float]:
    """The model's trained force range (both cells' common part), else 0 to 30 N."""
    if net is not None and getattr(net, "scaler_", None) is not None:
        lo = float(np.max(net.scaler_.y_min_))
        hi = float(np.min(net.scaler_.y_max_))
        if lo < hi:
            return (max(0.0, math.floor(lo * 10) / 10), math.ceil(hi * 10) / 10)
    return (0.0, 30.0)


@dataclass
class HmiOptions:
    """How to serve the HMI of a run.

    Attributes
    ----------
    host, port : str, int
        Bind address (127.0.0.1 unless told; port 0: any free port).
    setpoint_range_N : tuple of float
        Allowed set points, N.
    cert, key : Path or None
        HTTPS certificate and key (``flexmpc certs``); needed off loopback.
    insecure_http : bool
        Plain HTTP on a non-loopback address.
    info : dict
        Shown on the page (controller, model, machine).
    token : str
        The access token (default: ``$FLEXMPC_HMI_TOKEN``, else a new one).
    token_generated : bool
        Whether the token was generated here: only then is it printed with the address.
    """

    host: str = "127.0.0.1"
    port: int = 8050
    setpoint_range_N: tuple[float, float] = (0.0, 30.0)
    cert: Path | None = None
    key: Path | None = None
    insecure_http: bool = False
    info: dict = field(default_factory=dict)
    token: str = ""
    token_generated: bool = False

    def __post_init__(self) -> None:
        check_host_name(self.host, "--host")
        check_port(self.port, "--port")
        lo, hi = (float(v) for v in self.setpoint_range_N)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi <= 100.0):
            raise InputError(
                f"--setpoint-range-N {self.setpoint_range_N} must be LOW HIGH with 0 <= LOW < HIGH <= 100 N"
            )
        self.setpoint_range_N = (lo, hi)
        self.tls = check_tls(self.host, self.cert, self.key, self.insecure_http)
        if not self.token:
            self.token, self.token_generated = resolve_token()

    def start(self, machine):
        """Create the rings and spawn the HMI process; return ``(link, process)``."""
        # lazy: the HMI machinery loads only when a run asks for the page
        from flexmpc.hmi.link import HmiLink
        from flexmpc.hmi.process import start_hmi
        from flexmpc.hmi.server import HmiConfig

        link = HmiLink(self.setpoint_range_N)
        sup_retract = self.info.get("retract_V")
        info = {
            **self.info, "period_s": float(machine.control_period_s),
            "input_limits_V": np.asarray(machine.input_limits_V).tolist(),
            "retract_V": sup_retract,
        }
        cfg = HmiConfig(
            host=self.host, port=self.port, token=self.token, rings=link.names,
            setpoint_range_N=list(self.setpoint_range_N),
            cert_path=str(self.cert) if self.cert else None,
            key_path=str(self.key) if self.key else None, info=info,
        )
        try:
            proc = start_hmi(cfg)
        except BaseException:
            link.unlink()
            raise
        return link, proc

    def watchdog(self, proc):
        """The started watchdog of the HMI process ``proc`` (its death warned, restarts)."""
        # lazy: the HMI machinery loads only when a run asks for the page
        from flexmpc.hmi.process import HmiWatchdog

        return HmiWatchdog(proc, show_token=self.token_generated).start()
