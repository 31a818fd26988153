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

from flexmpc._limits import COMMAND_MAX_V, COMMAND_MIN_V
from flexmpc._validate import check_bool, check_int, check_number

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

# (low, high, low_inclusive, high_inclusive) for scalar floats; pairs are checked element-wise.
_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "web_speed_mm_per_s": (0.0, 100.0, False, True),
    "web_tension_N": (1.0, 200.0, True, True),
    "flexure_stiffness_N_per_mm": (1.0, 100.0, True, True),
    "stamp_modulus_MPa": (0.1, 20.0, True, True),
    "runout_um": (0.0, 200.0, True, True),
    "misalignment_mm": (-2.9, 2.9, True, True),
    "loadcell_noise_N": (0.0, 5.0, True, True),
    "loadcell_resolution_N": (0.0, 1.0, True, True),
    "temperature_drift_K_per_h": (-20.0, 20.0, True, True),
    "control_period_s": (1e-4, 1.0, True, True),
    "substeps_per_period": (1, 1000, True, True),
    "command_delay_periods": (0, 10, True, True),
    "loadcell_filter_time_constant_s": (0.0, 1.0, True, True),
    "n_strips": (1, 200, True, True),
    "amplifier_gain_A_per_V": (1e-3, 10.0, True, True),
    "amplifier_time_constant_s": (1e-6, 0.01, True, True),
    "vca_force_constant_N_per_A": (1.0, 500.0, True, True),
    "vca_coil_factor": (0.5, 1.5, True, True),
    "vca_stroke_loss_per_mm2": (0.0, 0.05, True, True),
    "magnet_temp_coeff_per_K": (-0.01, 0.01, True, True),
    "flexure_stiffening_length_mm": (1.0, 1000.0, True, True),
    "flexure_damping_N_s_per_mm": (0.0, 10.0, True, True),
    "flexure_range_mm": (0.5, 20.0, True, True),
    "hard_stop_stiffness_N_per_mm": (10.0, 5000.0, True, True),
    "end_mass_kg": (0.01, 20.0, True, True),
    "roller_mass_kg": (0.01, 50.0, True, True),
    "roller_length_mm": (10.0, 2000.0, True, True),
    "flexure_span_mm": (10.0, 2000.0, True, True),
    "print_roller_radius_mm": (5.0, 500.0, True, True),
    "impression_roller_radius_mm": (5.0, 500.0, True, True),
    "contact_width_mm": (1.0, 2000.0, True, True),
    "stamp_thickness_mm": (0.1, 20.0, True, True),
    "contact_exponent": (1.0, 2.0, True, True),
    "stamp_damping_N_s_per_mm": (0.0, 10.0, True, True),
    "stamp_damping_ref_indentation_mm": (1e-3, 1.0, True, True),
    "viscoelastic_time_constant_s": (1e-3, 100.0, True, True),
    "viscoelastic_ratio": (0.0, 2.0, True, True),
    "stamp_modulus_temp_coeff_per_K": (-0.05, 0.05, True, True),
    "runout_2x_ratio": (0.0, 2.0, True, True),
    "runout_tilt_ratio": (0.0, 2.0, True, True),
    "impression_runout_um": (0.0, 200.0, True, True),
    "wrap_angle_deg": (0.0, 180.0, True, True),
    "loadcell_zero_drift_N_per_K": (-1.0, 1.0, True, True),
    "web_modulus_MPa": (10.0, 500_000.0, True, True),
    "web_width_mm": (1.0, 5000.0, True, True),
    "web_thickness_mm": (1e-3, 5.0, True, True),
    "span_length_mm": (10.0, 20_000.0, True, True),
    "winder_radius_mm": (5.0, 2000.0, True, True),
    "winder_inertia_kg_m2": (1e-5, 100.0, True, True),
    "winder_friction_N_m_s": (0.0, 10.0, True, True),
    "rewind_eccentricity_um": (0.0, 1000.0, True, True),
    "speed_loop_kp_N_m_s_per_m": (0.0, 1e4, True, True),
    "speed_loop_ki_N_m_per_m": (0.0, 1e5, True, True),
    "tension_loop_kp_m": (0.0, 10.0, True, True),
    "tension_loop_ki_m_per_s": (0.0, 100.0, True, True),
    "tension_loop_kd_N_m_s_per_m": (0.0, 1e4, True, True),
    "tension_sensor_noise_N": (0.0, 10.0, True, True),
    "rewind_torque_noise_N_m": (0.0, 10.0, True, True),
    "rewind_torque_noise_time_constant_s": (1e-3, 1000.0, True, True),
    "initial_temperature_offset_K": (-50.0, 50.0, True, True),
    "command_min_V": (-10.0, 10.0, True, True),
    "command_max_V": (-10.0, 10.0, True, True),
    "initial_command_V": (-10.0, 10.0, True, True),
}

_PAIR_KEYS = frozenset(
    {
        "misalignment_mm",
        "vca_coil_factor",
        "loadcell_zero_drift_N_per_K",
        "command_min_V",
        "command_max_V",
        "initial_command_V",
    }
)
_INT_KEYS = frozenset({"substeps_per_period", "n_strips", "command_delay_periods"})
_BOOL_KEYS = frozenset({"disturbances"})

#: Gaps at (inner, outer) end that make (4.75 V, 1.0 V) give 13 N at both ends on the nominal
#: twin (calibrated with :func:`flexmpc.plant.equilibrium.calibrate_misalignment_mm`).
DEFAULT_MISALIGNMENT_MM: Pair = (1.3514, -0.8159)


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

    # Fields are declarations (name: type = default), alike in shape to the other settings
    # classes' fields; their checks are the one range check of flexmpc._validate.
    # --- public keys (twin.md) ---------------------------------------------------------------
    web_speed_mm_per_s: float = 1.0
    web_tension_N: float = 20.0
    flexure_stiffness_N_per_mm: float = 10.0
    stamp_modulus_MPa: float = 1.5
    runout_um: float = 10.0
    misalignment_mm: Pair = DEFAULT_MISALIGNMENT_MM
    loadcell_noise_N: float = 0.015
    loadcell_resolution_N: float = 0.03
    temperature_drift_K_per_h: float = 1.0
    disturbances: bool = True
    # --- timing --------------------------------------------------------------------------------
    control_period_s: float = 0.01
    substeps_per_period: int = 20
    #: Whole control periods between the controller's command and the amplifier's input (the
    #: real-time controller's I/O latency); 0: the command acts over the period it is computed.
    command_delay_periods: int = 0
    # --- load-cell signal chain ----------------------------------------------------------------
    #: First-order low-pass of the load-cell conditioning (bridge amplifier / ADC filter), s; 0:
    #: none. Applied to the period-mean force before the noise and quantisation of the reading.
    loadcell_filter_time_constant_s: float = 0.0
    # --- amplifier and voice-coil actuators ----------------------------------------------------
    amplifier_gain_A_per_V: float = 0.1
    amplifier_time_constant_s: float = 2e-4
    vca_force_constant_N_per_A: float = 59.6
    vca_coil_factor: Pair = (1.0, 1.0)
    vca_stroke_loss_per_mm2: float = 0.02 / 9.0
    magnet_temp_coeff_per_K: float = -1e-3
    command_min_V: Pair = COMMAND_MIN_V
    command_max_V: Pair = COMMAND_MAX_V
    initial_command_V: Pair = (4.75, 1.0)
    # --- flexures and roller ----------------------------------------------------------------
    flexure_stiffening_length_mm: float = 8.0
    flexure_damping_N_s_per_mm: float = 0.02
    flexure_range_mm: float = 3.0
    hard_stop_stiffness_N_per_mm: float = 300.0
    end_mass_kg: float = 0.25
    roller_mass_kg: float = 0.9
    roller_length_mm: float = 120.0
    flexure_span_mm: float = 200.0
    print_roller_radius_mm: float = 27.0
    impression_roller_radius_mm: float = 27.5
    # --- stamp-web contact ------------------------------------------------------------------
    contact_width_mm: float = 88.9
    n_strips: int = 8
    stamp_thickness_mm: float = 2.0
    contact_exponent: float = 1.5
    stamp_damping_N_s_per_mm: float = 0.2
    stamp_damping_ref_indentation_mm: float = 0.12
    viscoelastic_time_constant_s: float = 0.15
    viscoelastic_ratio: float = 0.15
    stamp_modulus_temp_coeff_per_K: float = 3e-3
    # --- disturbances -------------------------------------------------------------------------
    runout_2x_ratio: float = 0.3
    runout_tilt_ratio: float = 0.3
    impression_runout_um: float = 5.0
    wrap_angle_deg: float = 30.0
    loadcell_zero_drift_N_per_K: Pair = (0.02, 0.01)
    initial_temperature_offset_K: float = 0.0
    # --- web transport --------------------------------------------------------------------------
    web_modulus_MPa: float = 4000.0
    web_width_mm: float = 100.0
    web_thickness_mm: float = 0.1
    span_length_mm: float = 800.0
    winder_radius_mm: float = 50.0
    winder_inertia_kg_m2: float = 0.02
    winder_friction_N_m_s: float = 1e-4
    rewind_eccentricity_um: float = 20.0
    speed_loop_kp_N_m_s_per_m: float = 40.0
    speed_loop_ki_N_m_per_m: float = 1000.0
    tension_loop_kp_m: float = 0.05
    tension_loop_ki_m_per_s: float = 0.5
    tension_loop_kd_N_m_s_per_m: float = 20.0
    tension_sensor_noise_N: float = 0.05
    rewind_torque_noise_N_m: float = 0.04
    rewind_torque_noise_time_constant_s: float = 0.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, _validated(f.name, value))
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
        converted = {}
        for key, value in values.items():
            if key in _PAIR_KEYS and isinstance(value, list):
                value = tuple(value)
            converted[key] = value
        return cls(**converted)

    @classmethod
    def from_toml(cls, path: str | Path) -> PlantParams:
        """Read a TOML file with a ``[plant]`` table.

        An optional top-level ``variant = "NAME"`` (one of :data:`PLANT_VARIANTS`) starts from
        that variant; the ``[plant]`` table then overrides its values.

        Raises
        ------
        PlantParamsError
            If the file is unreadable or malformed, has no ``[plant]`` table, or a key is unknown,
            of the wrong type or out of range; the message names the key.
        """
        path = Path(path)
        try:
            with path.open("rb") as fh:
                doc = tomllib.load(fh)
        except FileNotFoundError:
            raise PlantParamsError(f"plant file {str(path)!r} does not exist") from None
        except UnicodeDecodeError:
            raise PlantParamsError(f"plant file {str(path)!r} is not UTF-8 text") from None
        except OSError as exc:  # a directory, no permission, ...
            raise PlantParamsError(
                f"plant file {str(path)!r} cannot be read: {exc.strerror or exc}"
            ) from None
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


def _validated(name: str, value: Any) -> Any:
    label = f"plant parameter {name!r}"
    if name in _BOOL_KEYS:
        return check_bool(name, value, label=label, error=PlantParamsError)
    if name in _INT_KEYS:
        lo, hi, _, _ = _RANGES[name]
        check_int(name, value, lo, hi, label=label, error=PlantParamsError)
        return value
    lo, hi, lo_inc, hi_inc = _RANGES[name]
    bounds = {"low": lo, "high": hi, "low_open": not lo_inc, "high_open": not hi_inc,
              "label": label, "error": PlantParamsError}
    if name in _PAIR_KEYS:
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
