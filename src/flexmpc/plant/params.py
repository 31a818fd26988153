"""Parameters of the digital twin of the flexure-based R2R contact-printing module.

Every parameter carries its unit in its name.  The public keys of ``shared/design/twin.md`` (the
ten "fixed" configuration names) are kept verbatim; the others are engineering assumptions sized
from standard formulas and documented in ``docs/twin.md``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexmpc import _io
from flexmpc._limits import COMMAND_MAX_V, COMMAND_MIN_V, MAX_SENSOR_FILTER_S
from flexmpc._validate import check_bool, check_int, check_number
from flexmpc.errors import InputError

__all__ = ["PlantParams", "PlantParamsError", "PUBLIC_KEYS", "PLANT_VARIANTS", "plant_variant"]

#: Named plant variants: ``fast`` (the defaults of :class:`PlantParams`, the twin as first
#: built) and those shipped as ``flexmpc/data/plant_<name>.toml`` (``docs/twin.md``).
PLANT_VARIANTS: tuple[str, ...] = ("fast", "calibrated")
_DATA_DIR = Path(__file__).resolve().parent.parent / "data"


class PlantParamsError(ValueError):
    """A plant parameter (from code or a TOML file) is unknown, of the wrong type or out of range."""


#: The fixed public configuration names of the twin (twin.md); users and tests rely on them.
PUBLIC_KEYS: tuple[str, ...] = (
    "web_speed_mm_per_s",
    "web_tension_N",
    "flexure_stiffness_N_per_mm",
    "stamp_modulus_MPa",
    "runout_um",
    "misalignment_mm",
    "loadcell_noise_N",
    "loadcell_resolution_N",
    "temperature_drift_K_per_h",
    "disturbances",
)

Pair = tuple[float, float]


#: Gaps at (inner, outer) end that make (4.75 V, 1.0 V) give 13 N at both ends on the nominal
#: twin (calibrated with :func:`flexmpc.plant.equilibrium.calibrate_misalignment_mm`).
DEFAULT_MISALIGNMENT_MM: Pair = (1.3514, -0.8159)


def _param(default: Any, low: float, high: float, *, low_open: bool = False) -> Any:
    """A parameter's field: its default and the range it is checked against, ``[low, high]``
    (``(low, high]`` with ``low_open``); a pair's elements are each checked against it."""
    return dataclasses.field(default=default, metadata={"range": (low, high, low_open)})


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of :class:`~flexmpc.plant.FlexurePrinterTwin`.

    All values are validated at construction; use :func:`dataclasses.replace` for variants and
    :meth:`from_toml` to read a ``[plant]`` table.  Indices 0 and 1 of the pairs are the inner and
    outer end.  See ``docs/twin.md`` for where each value comes from.

    Parameters
    ----------
    **fields
        One keyword per parameter, each with its unit in its name (``web_tension_N``,
        ``flexure_stiffness_N_per_mm``, ``command_max_V``, ...); the public ones are
        :data:`PUBLIC_KEYS`.  Omitted ones keep the nominal twin's value.

    Raises
    ------
    PlantParamsError
        For a value of the wrong type or out of its range, naming the parameter.
    """

    # One declaration a parameter: its type, its default and its range (_param); the checks are
    # the one range check of flexmpc._validate (_validated).
    # --- public keys (twin.md) ---------------------------------------------------------------
    web_speed_mm_per_s: float = _param(1.0, 0.0, 100.0, low_open=True)
    web_tension_N: float = _param(20.0, 1.0, 200.0)
    flexure_stiffness_N_per_mm: float = _param(10.0, 1.0, 100.0)
    stamp_modulus_MPa: float = _param(1.5, 0.1, 20.0)
    runout_um: float = _param(10.0, 0.0, 200.0)
    misalignment_mm: Pair = _param(DEFAULT_MISALIGNMENT_MM, -2.9, 2.9)
    loadcell_noise_N: float = _param(0.015, 0.0, 5.0)
    loadcell_resolution_N: float = _param(0.03, 0.0, 1.0)
    temperature_drift_K_per_h: float = _param(1.0, -20.0, 20.0)
    disturbances: bool = True
    # --- timing --------------------------------------------------------------------------------
    control_period_s: float = _param(0.01, 1e-4, 1.0)
    substeps_per_period: int = _param(20, 1, 1000)
    #: Whole control periods between the controller's command and the amplifier's input (the
    #: real-time controller's I/O latency); 0: the command acts over the period it is computed.
    command_delay_periods: int = _param(0, 0, 10)
    # --- load-cell signal chain ----------------------------------------------------------------
    #: First-order low-pass of the load-cell conditioning (bridge amplifier / ADC filter), s; 0:
    #: none. Applied to the period-mean force before the noise and quantisation of the reading.
    loadcell_filter_time_constant_s: float = _param(0.0, 0.0, MAX_SENSOR_FILTER_S)
    # --- amplifier and voice-coil actuators ----------------------------------------------------
    amplifier_gain_A_per_V: float = _param(0.1, 1e-3, 10.0)
    amplifier_time_constant_s: float = _param(2e-4, 1e-6, 0.01)
    vca_force_constant_N_per_A: float = _param(59.6, 1.0, 500.0)
    vca_coil_factor: Pair = _param((1.0, 1.0), 0.5, 1.5)
    vca_stroke_loss_per_mm2: float = _param(0.02 / 9.0, 0.0, 0.05)
    magnet_temp_coeff_per_K: float = _param(-1e-3, -0.01, 0.01)
    command_min_V: Pair = _param(COMMAND_MIN_V, -10.0, 10.0)
    command_max_V: Pair = _param(COMMAND_MAX_V, -10.0, 10.0)
    initial_command_V: Pair = _param((4.75, 1.0), -10.0, 10.0)
    # --- flexures and roller ----------------------------------------------------------------
    flexure_stiffening_length_mm: float = _param(8.0, 1.0, 1000.0)
    flexure_damping_N_s_per_mm: float = _param(0.02, 0.0, 10.0)
    flexure_range_mm: float = _param(3.0, 0.5, 20.0)
    hard_stop_stiffness_N_per_mm: float = _param(300.0, 10.0, 5000.0)
    end_mass_kg: float = _param(0.25, 0.01, 20.0)
    roller_mass_kg: float = _param(0.9, 0.01, 50.0)
    roller_length_mm: float = _param(120.0, 10.0, 2000.0)
    flexure_span_mm: float = _param(200.0, 10.0, 2000.0)
    print_roller_radius_mm: float = _param(27.0, 5.0, 500.0)
    impression_roller_radius_mm: float = _param(27.5, 5.0, 500.0)
    # --- stamp-web contact ------------------------------------------------------------------
    contact_width_mm: float = _param(88.9, 1.0, 2000.0)
    n_strips: int = _param(8, 1, 200)
    stamp_thickness_mm: float = _param(2.0, 0.1, 20.0)
    contact_exponent: float = _param(1.5, 1.0, 2.0)
    stamp_damping_N_s_per_mm: float = _param(0.2, 0.0, 10.0)
    stamp_damping_ref_indentation_mm: float = _param(0.12, 1e-3, 1.0)
    viscoelastic_time_constant_s: float = _param(0.15, 1e-3, 100.0)
    viscoelastic_ratio: float = _param(0.15, 0.0, 2.0)
    stamp_modulus_temp_coeff_per_K: float = _param(3e-3, -0.05, 0.05)
    # --- disturbances -------------------------------------------------------------------------
    runout_2x_ratio: float = _param(0.3, 0.0, 2.0)
    runout_tilt_ratio: float = _param(0.3, 0.0, 2.0)
    impression_runout_um: float = _param(5.0, 0.0, 200.0)
    wrap_angle_deg: float = _param(30.0, 0.0, 180.0)
    loadcell_zero_drift_N_per_K: Pair = _param((0.02, 0.01), -1.0, 1.0)
    initial_temperature_offset_K: float = _param(0.0, -50.0, 50.0)
    # --- web transport --------------------------------------------------------------------------
    web_modulus_MPa: float = _param(4000.0, 10.0, 500_000.0)
    web_width_mm: float = _param(100.0, 1.0, 5000.0)
    web_thickness_mm: float = _param(0.1, 1e-3, 5.0)
    span_length_mm: float = _param(800.0, 10.0, 20_000.0)
    winder_radius_mm: float = _param(50.0, 5.0, 2000.0)
    winder_inertia_kg_m2: float = _param(0.02, 1e-5, 100.0)
    winder_friction_N_m_s: float = _param(1e-4, 0.0, 10.0)
    rewind_eccentricity_um: float = _param(20.0, 0.0, 1000.0)
    speed_loop_kp_N_m_s_per_m: float = _param(40.0, 0.0, 1e4)
    speed_loop_ki_N_m_per_m: float = _param(1000.0, 0.0, 1e5)
    tension_loop_kp_m: float = _param(0.05, 0.0, 10.0)
    tension_loop_ki_m_per_s: float = _param(0.5, 0.0, 100.0)
    tension_loop_kd_N_m_s_per_m: float = _param(20.0, 0.0, 1e4)
    tension_sensor_noise_N: float = _param(0.05, 0.0, 10.0)
    rewind_torque_noise_N_m: float = _param(0.04, 0.0, 10.0)
    rewind_torque_noise_time_constant_s: float = _param(0.5, 1e-3, 1000.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, _validated(f, value))
        for k in range(2):
            if not self.command_min_V[k] < self.command_max_V[k]:
                raise PlantParamsError(
                    f"command_min_V[{k}] = {self.command_min_V[k]} must be below "
                    f"command_max_V[{k}] = {self.command_max_V[k]}"
                )
        if self.roller_length_mm > self.flexure_span_mm:
            raise PlantParamsError(
                f"roller_length_mm = {self.roller_length_mm} must not exceed "
                f"flexure_span_mm = {self.flexure_span_mm}"
            )
        if self.contact_width_mm > self.roller_length_mm:
            raise PlantParamsError(
                f"contact_width_mm = {self.contact_width_mm} must not exceed "
                f"roller_length_mm = {self.roller_length_mm}"
            )

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> PlantParams:
        """Build from a mapping of parameter names to values, rejecting unknown keys."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise PlantParamsError(
                f"unknown plant parameter {unknown[0]!r}; known keys include "
                f"{', '.join(PUBLIC_KEYS)} (see docs/twin.md for all)"
            )
        pairs = {f.name for f in dataclasses.fields(cls) if f.type == "Pair"}
        converted = {}
        for key, value in values.items():
            if key in pairs and isinstance(value, list):
                value = tuple(value)
            converted[key] = value
        return cls(**converted)

    @classmethod
    def from_toml(cls, path: str | Path) -> PlantParams:
        """Read a TOML file with a ``[plant]`` table.

        An optional top-level ``variant = "NAME"`` (one of :data:`PLANT_VARIANTS`) starts from
        that variant; the ``[plant]`` table then overrides its values.

        The file is read by :func:`flexmpc._io.read_text_bounded`: a regular file of at most
        :data:`flexmpc._io.MAX_TOML_BYTES`.

        Raises
        ------
        PlantParamsError
            If the file is unreadable or malformed, has no ``[plant]`` table, or a key is unknown,
            of the wrong type or out of range; the message names the key.
        """
        try:  # a regular file of at most MAX_TOML_BYTES, never a FIFO or a device
            path = _io.check_path(path, "plant file")
            text = _io.read_text_bounded(path, max_bytes=_io.MAX_TOML_BYTES, what="plant file",
                                         kind="TOML")
        except InputError as exc:
            raise PlantParamsError(str(exc)) from None
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise PlantParamsError(f"plant file {str(path)!r} is not valid TOML: {exc}") from None
        unknown_tables = sorted(set(doc) - {"plant", "variant"})
        if unknown_tables:
            raise PlantParamsError(
                f"plant file {str(path)!r}: unknown table or key {unknown_tables[0]!r}; "
                "only a [plant] table and a variant = \"NAME\" key are allowed"
            )
        table = doc.get("plant", {})
        if not isinstance(table, dict):
            raise PlantParamsError(f"plant file {str(path)!r}: 'plant' must be a table")
        if "variant" not in doc:
            return cls.from_mapping(table)
        base = plant_variant(doc["variant"])
        return cls.from_mapping({**base.to_dict(), **table})

    @property
    def loop_delay_periods(self) -> int:
        """The twin's loop delay ``d``, periods: the first reading that shows a command comes
        one period after it (the period's mean under it) plus the I/O delay
        ``command_delay_periods`` (the fast twin 1, the calibrated twin 2)."""
        return 1 + int(self.command_delay_periods)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of every parameter (pairs as lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def to_toml(self) -> str:
        """The parameters as a TOML ``[plant]`` table (round-trips through :meth:`from_toml`)."""
        lines = ["[plant]"]
        for key, v in self.to_dict().items():
            if isinstance(v, bool):
                lines.append(f"{key} = {'true' if v else 'false'}")
            elif isinstance(v, list):
                lines.append(f"{key} = [{', '.join(repr(float(x)) for x in v)}]")
            else:
                lines.append(f"{key} = {v!r}")
        return "\n".join(lines) + "\n"


def _validated(f: dataclasses.Field, value: Any) -> Any:
    """``value`` of parameter ``f`` checked against its type (``f.type``: ``bool``, ``int``,
    ``Pair`` or ``float``) and its range (``f.metadata["range"]``, :func:`_param`)."""
    name = f.name
    label = f"plant parameter {name!r}"
    if f.type == "bool":
        return check_bool(name, value, label=label, error=PlantParamsError)
    lo, hi, lo_open = f.metadata["range"]
    if f.type == "int":
        check_int(name, value, lo, hi, label=label, error=PlantParamsError)
        return value
    bounds = {"low": lo, "high": hi, "low_open": lo_open, "label": label,
              "error": PlantParamsError}
    if f.type == "Pair":
        if not isinstance(value, (tuple, list)) or len(value) != 2:
            raise PlantParamsError(
                f"plant parameter {name!r} must be a pair [inner, outer] of numbers, got {value!r}"
            )
        return tuple(check_number(name, v, **bounds) for v in value)
    return check_number(name, value, **bounds)


def plant_variant(name: str) -> PlantParams:
    """The plant variant called ``name`` (:data:`PLANT_VARIANTS`).

    Raises
    ------
    PlantParamsError
        If ``name`` is not a variant.
    """
    if name == "fast":
        return PlantParams()
    if not isinstance(name, str) or name not in PLANT_VARIANTS:
        raise PlantParamsError(
            f"plant variant {name!r} is not one of {', '.join(PLANT_VARIANTS)}"
        )
    path = _DATA_DIR / f"plant_{name}.toml"
    with path.open("rb") as fh:
        doc = tomllib.load(fh)
    return PlantParams.from_mapping(doc["plant"])
