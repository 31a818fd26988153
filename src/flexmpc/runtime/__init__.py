"""The real-machine layer: real-time loop, safety supervisor, run log, OPC UA adapter.

See ``docs/runtime.md``.  The OPC UA parts (:mod:`flexmpc.runtime.opcua_server`,
:mod:`flexmpc.runtime.opcua_client`, :mod:`flexmpc.runtime.security`) are imported on use.
"""

from flexmpc.runtime.checks import MeasurementLimits, check_measurement, limit_command
from flexmpc.runtime.decision import EngagementRecord, PeriodDecision
from flexmpc.runtime.machine import Machine, MachineConnectionError, SimulatedMachine
from flexmpc.runtime.runlog import RUN_LOG_COLUMNS, RunLogWriter, read_run_log
from flexmpc.runtime.runner import Backoff, RunAborted, Runner, RunResult, stop_on_signals
from flexmpc.runtime.supervisor import (
    DEFAULT_RETRACT_V,
    InlineCall,
    State,
    Supervisor,
    SupervisorConfig,
    ThreadedCall,
    Transition,
)
from flexmpc.runtime.timing import LoopStats, SimulatedClock, WallClock

__all__ = [
    "Backoff",
    "DEFAULT_RETRACT_V",
    "EngagementRecord",
    "InlineCall",
    "LoopStats",
    "Machine",
    "MachineConnectionError",
    "MeasurementLimits",
    "PeriodDecision",
    "RUN_LOG_COLUMNS",
    "RunAborted",
    "RunLogWriter",
    "RunResult",
    "Runner",
    "SimulatedClock",
    "SimulatedMachine",
    "State",
    "Supervisor",
    "SupervisorConfig",
    "ThreadedCall",
    "Transition",
    "WallClock",
    "check_measurement",
    "limit_command",
    "read_run_log",
    "stop_on_signals",
]
