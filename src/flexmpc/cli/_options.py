"""Options shared by several commands, declared once, each with its range checked where parsed.

Every numeric option is bounded in physical terms, so that the time and memory of a command are
known before it starts: a bad value is a usage error (exit status 2) naming the option, the value
and the allowed range; NaN and infinities are refused.  :data:`FLAGS` maps the library's
parameter names (as :class:`~flexmpc.errors.InputError` ``param`` carries them) to the options.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from flexmpc.control.specs import CONTROLLER_NAMES, MODEL_CONTROLLERS

__all__ = [
    "FLAGS",
    "MAX_RUN_S",
    "MAX_SETTLE_S",
    "MAX_SIMULATE_S",
    "SEED_MAX",
    "ConfigOpt",
    "ControllerOpt",
    "LevelOpt",
    "ModelOpt",
    "PLANT_HELP",
    "PlantNameOpt",
    "PlantOpt",
    "ReferenceOpt",
    "RetractOpt",
    "RmseFromOpt",
    "SEED_HELP",
    "SeedOpt",
    "SettleOpt",
    "UOpt",
    "duration_opt",
    "finite",
    "switch_opt",
    "voltage_pair_opt",
]

#: Largest seed (the twin's and numpy's generators take 32-bit seeds without surprise).
SEED_MAX = 2**32 - 1
#: Longest simulated run, s (360,000 periods of 10 ms: a trace of about 50 MB).
MAX_SIMULATE_S = 3600.0
#: Longest real-time run given a duration, s (one day; without one it runs until stopped).
MAX_RUN_S = 86_400.0
#: Longest unrecorded settling before a simulated run, s.
MAX_SETTLE_S = 600.0
#: Largest command magnitude any option may name, V (the amplifiers' range is within it).
MAX_COMMAND_V = 10.0

#: Library parameter name -> option, for messages of :class:`~flexmpc.errors.InputError`.
FLAGS = {
    "u_V": "--u-V",
    "model": "--model",
    "controller": "--controller",
    "config": "--config",
    "reference": "--reference",
    "level_N": "--level-N",
    "duration_s": "--duration-s",
    "settle_s": "--settle-s",
    "lags": "--lags",
    "out_dir": "--out",
    "input_limits_V": "input_limits_V (in --config)",
    "cert_path": "--cert",
    "key_path": "--key",
    "server_cert_path": "--server-cert",
    "trusted_client_certs": "--trust",
    "password_file": "--password-file",
    "users": "--user",
    "user": "--user",
    "insecure": "--insecure",
    "overwrite": "--force",
    "name": "--name",
    "days": "--days",
    "host": "--host",
    "port": "--port",
    "url": "--machine",
    "watchdog_periods": "--watchdog-periods",
}


def finite(option: str, lo: float, hi: float, *, lo_open: bool = False):
    """A click callback refusing a value (or each of a tuple) outside ``[lo, hi]`` or not finite."""

    def check(value: Any) -> Any:
        if value is None:
            return value
        values = value if isinstance(value, (tuple, list)) else (value,)
        for v in values:
            ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
            if not ok:
                lb = "(" if lo_open else "["
                raise typer.BadParameter(
                    f"{v!r} is not a finite number in {lb}{lo:g}, {hi:g}]", param_hint=option
                )
        return value

    return check


def duration_opt(help: str, hi: float):
    """``--duration-s``, a positive duration up to ``hi`` seconds."""
    return Annotated[
        float | None,
        typer.Option("--duration-s", help=f"{help} (at most {hi:g} s)",
                     callback=finite("--duration-s", 0.0, hi, lo_open=True)),
    ]


def _seconds_opt(option: str, help: str):
    """A duration option in [0, MAX_SETTLE_S] s."""
    return Annotated[
        float,
        typer.Option(option, help=f"{help} (at most {MAX_SETTLE_S:g} s)",
                     callback=finite(option, 0.0, MAX_SETTLE_S)),
    ]


#: ``--settle-s``: unrecorded settling before a simulated run (simulate, compare).
SettleOpt = _seconds_opt("--settle-s", "unrecorded settling on the first reference value "
                                       "before each run, s")
#: ``--rmse-from-s``: where a real-time run's ``rmse_settled_N`` starts (run).
RmseFromOpt = _seconds_opt("--rmse-from-s", "rmse_settled_N counts from this time on, s")


def switch_opt(flags: str, help: str):
    """An on/off switch, ``flags`` ``"--name/--no-name"``."""
    return Annotated[bool, typer.Option(flags, help=help)]


def voltage_pair_opt(option: str, help: str):
    """An optional pair of commands (INNER OUTER or LOW HIGH), each in [-10, 10] V."""
    return Annotated[
        tuple[float, float] | None,
        typer.Option(option, help=help, callback=finite(option, -MAX_COMMAND_V, MAX_COMMAND_V)),
    ]


#: What ``--seed`` means in every command: one seed for all the command draws.
SEED_HELP = ("seed of everything the command draws: the twin's noise and runout, and where "
             "the command identifies the excitation and the network's first weights (the base "
             "of every task's seed in reproduce)")
SeedOpt = Annotated[int, typer.Option("--seed", help=SEED_HELP, min=0, max=SEED_MAX)]
ControllerOpt = Annotated[
    str, typer.Option(help="controller name: " + ", ".join(CONTROLLER_NAMES)
                      + " (" + ", ".join(MODEL_CONTROLLERS) + " need --model)")
]
ModelOpt = Annotated[Path | None, typer.Option(help="identified model, .npz (MPC controllers)")]
UOpt = Annotated[
    tuple[float, float] | None,
    typer.Option("--u-V", help="constant command INNER OUTER, V (controller constant)",
                 callback=finite("--u-V", -MAX_COMMAND_V, MAX_COMMAND_V)),
]
#: What ``--plant`` means in every command.
PLANT_HELP = "plant: a variant (fast, calibrated) or a TOML [plant] file"
PlantOpt = Annotated[Path | None, typer.Option("--plant", help=PLANT_HELP)]
#: ``--plant`` where the command keeps the name as given (reproduce records it).
PlantNameOpt = Annotated[str, typer.Option("--plant", help=PLANT_HELP)]
ConfigOpt = Annotated[Path | None, typer.Option(help="controller settings, TOML [controller]")]
ReferenceOpt = Annotated[
    str, typer.Option(help="step, ramp, sine, constant or a CSV profile")
]
LevelOpt = Annotated[
    float,
    typer.Option("--level-N", help="force of --reference constant, N (within the machine's reach)",
                 callback=finite("--level-N", 0.0, 100.0)),
]
RetractOpt = Annotated[
    tuple[float, float],
    typer.Option("--retract-V", help="safe-state command INNER OUTER, V",
                 callback=finite("--retract-V", -MAX_COMMAND_V, MAX_COMMAND_V)),
]
