"""What one supervised run is made of: ``flexmpc run``'s options as one frozen value.

``flexmpc run`` takes its options' defaults from :class:`RunSpec` and builds one from its
command line; ``flexmpc hmi --twin`` builds one with the fields it sets (the twin, the page,
a disarmed start) and run's defaults for the rest. :func:`flexmpc.cli.run.execute` takes the
spec. A default is so written once (the supervisor's own defaults are held equal by a test).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flexmpc._limits import RETRACT_V
from flexmpc.cli._machine import DEFAULT_CLIENT, ClientOptions

__all__ = ["RunSpec", "RUN_DEFAULTS"]


@dataclass(frozen=True)
class RunSpec:
    """One supervised run (each field is the ``flexmpc run`` option of the same name).

    Attributes
    ----------
    machine : str
        ``opc.tcp://HOST:PORT`` or ``twin``.
    controller, fallback : str
        Controller names (``fallback``: or ``none``).
    model : Path or None
        Identified model, ``.npz``.
    u_V : (float, float) or None
        Command of the ``constant`` controller, V.
    reference : str
        Reference kind or CSV profile; ``level_N`` its constant level, N.
    duration_s : float or None
        Run time, s (None: until a signal).
    retract_V : (float, float)
        Retract command, V.
    hold_s, max_rmse_N, max_rate_V_per_s : float
        Bad periods ridden through, s; RMSE after engagement above which the run exits 3, N;
        command rate limit, V/s.
    client : ClientOptions
        OPC UA client options.
    tare : Path or None
    engage, fit_check, scheduling, subscribe, simulated_time, arm_at_start : bool
    handover_N : float or None
        Hand-over force, N (None: the model's).
    cpu : int or None
    plant : Path or None
        Plant of ``machine="twin"`` (variant name or TOML file).
    seed : int
    settle_s : float
        Start of ``rmse_settled_N``, s.
    json_out, log : Path or None
        Summary JSON and run log.
    hmi_host : str or None
        Serve the operator's page on this address (None: no page); ``hmi_port`` its port.
    setpoint_range_N : (float, float) or None
    hmi_cert, hmi_key : Path or None
    insecure_http : bool
    """

    machine: str
    controller: str = "constant"
    model: Path | None = None
    u_V: tuple[float, float] | None = None
    fallback: str = "pid"
    reference: str = "constant"
    level_N: float = 12.0
    duration_s: float | None = None
    retract_V: tuple[float, float] = RETRACT_V
    hold_s: float = 0.1
    max_rmse_N: float = 0.5
    max_rate_V_per_s: float = 50.0
    client: ClientOptions = DEFAULT_CLIENT
    tare: Path | None = None
    engage: bool = True
    handover_N: float | None = None
    fit_check: bool = True
    scheduling: bool = True
    cpu: int | None = None
    subscribe: bool = False
    plant: Path | None = None
    simulated_time: bool = False
    seed: int = 0
    settle_s: float = 2.0
    json_out: Path | None = None
    log: Path | None = None
    hmi_host: str | None = None
    hmi_port: int | None = None
    setpoint_range_N: tuple[float, float] | None = None
    hmi_cert: Path | None = None
    hmi_key: Path | None = None
    insecure_http: bool = False
    arm_at_start: bool = True


#: The defaults of every field but ``machine`` (the options' defaults of ``flexmpc run``).
RUN_DEFAULTS = RunSpec(machine="twin")
