"""The digital twin of the flexure-based R2R contact-printing module (``FlexurePrinterTwin``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexmpc.plant import layout as L
from flexmpc.plant import reference
from flexmpc.plant.dynamics import step_period as _step_period_numba
from flexmpc.plant.equilibrium import static_equilibrium
from flexmpc.plant.params import PlantParams

__all__ = ["FlexurePrinterTwin", "TwinState"]

#: The kernel's constants that are a parameter as it is: (index in :mod:`flexmpc.plant.layout`,
#: :class:`PlantParams` field); the others are computed in ``_constants``.
_AS_GIVEN: tuple[tuple[int, str], ...] = (
    (L.C_KF, "flexure_stiffness_N_per_mm"),
    (L.C_YS, "flexure_stiffening_length_mm"),
    (L.C_CF, "flexure_damping_N_s_per_mm"),
    (L.C_RANGE, "flexure_range_mm"),
    (L.C_KSTOP, "hard_stop_stiffness_N_per_mm"),
    (L.C_KAPPA, "vca_stroke_loss_per_mm2"),
    (L.C_ALPHA_T, "magnet_temp_coeff_per_K"),
    (L.C_G, "amplifier_gain_A_per_V"),
    (L.C_TAU_A, "amplifier_time_constant_s"),
    (L.C_LA, "flexure_span_mm"),
    (L.C_N, "contact_exponent"),
    (L.C_CZ, "stamp_damping_N_s_per_mm"),
    (L.C_DREF, "stamp_damping_ref_indentation_mm"),
    (L.C_TAUV, "viscoelastic_time_constant_s"),
    (L.C_BETA, "viscoelastic_ratio"),
    (L.C_ALPHA_E, "stamp_modulus_temp_coeff_per_K"),
    (L.C_RP, "print_roller_radius_mm"),
    (L.C_RI, "impression_roller_radius_mm"),
    (L.C_THETA0, "initial_temperature_offset_K"),
    (L.C_JW, "winder_inertia_kg_m2"),
    (L.C_BW, "winder_friction_N_m_s"),
    (L.C_TREF, "web_tension_N"),
    (L.C_KPV, "speed_loop_kp_N_m_s_per_m"),
    (L.C_KIV, "speed_loop_ki_N_m_per_m"),
    (L.C_KPT, "tension_loop_kp_m"),
    (L.C_KIT, "tension_loop_ki_m_per_s"),
    (L.C_KDT, "tension_loop_kd_N_m_s_per_m"),
)


@dataclass(frozen=True)
class TwinState:
    """The twin's true internal state, for diagnostics (never seen by a controller).

    Attributes
    ----------
    time_s : float
        Time since reset, s.
    displacement_mm : ndarray, shape (2,)
        Inner and outer end displacement (positive presses the stamp on the web), mm.
    velocity_mm_per_s : ndarray, shape (2,)
    current_A : ndarray, shape (2,)
        Coil currents, A.
    contact_force_N : ndarray, shape (2,)
        True contact reactions at the load cells by the lever rule, period mean, N.
    strip_force_N : ndarray, shape (n_strips,)
        Contact force of each strip now, N.
    indentation_mm : ndarray, shape (n_strips,)
    tension_N : float
        Web span tension, N.
    web_speed_mm_per_s : float
    print_roller_angle_rad : float
    temperature_offset_K : float
    faults : tuple of str
        Faults since reset (``"stroke_limit"`` when an end left the flexure range).
    """

    time_s: float
    displacement_mm: np.ndarray
    velocity_mm_per_s: np.ndarray
    current_A: np.ndarray
    contact_force_N: np.ndarray
    strip_force_N: np.ndarray
    indentation_mm: np.ndarray
    tension_N: float
    web_speed_mm_per_s: float
    print_roller_angle_rad: float
    temperature_offset_K: float
    faults: tuple[str, ...]


class FlexurePrinterTwin:
    """Physics-based simulator of the paper's printing module; implements ``Plant``.

    Two voice-coil actuators push the ends of a rigid print roller through two parallel-plate
    flexures; the PDMS stamp contacts the web across the 88.9 mm width (``n_strips`` Winkler strips
    with a viscoelastic power law); two load cells read the force at the impression roller's ends.
    Runout, web tension (from a simulated web-transport loop), temperature drift and load-cell
    noise and quantisation disturb the reading.  Equations: ``docs/twin.md``.

    Parameters
    ----------
    params : PlantParams, optional
        Physical parameters (defaults: the nominal twin).
    seed : int, optional
        Seed of the generator for noise and runout phases (default 0).
    backend : {"numba", "numpy"}
        Integration kernel: the compiled one, or the plain-numpy reference.

    Examples
    --------
    >>> twin = FlexurePrinterTwin(seed=1)
    >>> y0 = twin.reset(seed=1)
    >>> y1 = twin.step(np.array([4.75, 1.0]))
    """

    input_names: tuple[str, str] = ("u_inner_V", "u_outer_V")
    output_names: tuple[str, str] = ("force_inner_N", "force_outer_N")

    def __init__(
        self, params: PlantParams | None = None, *, seed: int | None = 0, backend: str = "numba"
    ) -> None:
        if params is None:
            params = PlantParams()
        if not isinstance(params, PlantParams):
            raise TypeError(f"params must be a PlantParams, got {type(params).__name__}")
        if backend not in ("numba", "numpy"):
            raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
        self.params = params
        self.backend = backend
        p = params
        self.control_period_s = p.control_period_s
        self.input_limits_V = np.array(
            [[p.command_min_V[0], p.command_max_V[0]], [p.command_min_V[1], p.command_max_V[1]]]
        )
        dw = p.contact_width_mm / p.n_strips
        x0 = p.flexure_span_mm / 2.0 - p.contact_width_mm / 2.0
        self._xs = x0 + dw * (np.arange(p.n_strips) + 0.5)
        self._strip_width_mm = dw
        self._c = self._constants()
        self._n_state = L.state_size(p.n_strips)
        self._work = np.zeros((6, self._n_state))
        self._out = np.zeros(L.N_OUT)
        self._d = np.zeros(L.N_DIST)
        self._sin_half_wrap = math.sin(math.radians(p.wrap_angle_deg) / 2.0)
        self._ou_decay = math.exp(-p.control_period_s / p.rewind_torque_noise_time_constant_s)
        self._rng = np.random.default_rng(seed)
        self._s = np.zeros(self._n_state)
        self._contact_N = np.zeros(2)
        self._torque_dist = 0.0
        self._faults: list[str] = []
        self._pending_u: list[np.ndarray] = []
        self._filtered_N = np.zeros(2)
        tau_f = p.loadcell_filter_time_constant_s
        self._filter_pole = math.exp(-p.control_period_s / tau_f) if tau_f > 0.0 else 0.0
        self.reset(seed=seed)

    # ---------------------------------------------------------------------------- construction
    def _constants(self) -> np.ndarray:
        p = self.params
        c = np.zeros(L.N_CONST)
        on = 1.0 if p.disturbances else 0.0
        m_e, m_r = p.end_mass_kg, p.roller_mass_kg
        r_m, len_m, la_m = (
            p.print_roller_radius_mm / 1000.0,
            p.roller_length_mm / 1000.0,
            p.flexure_span_mm / 1000.0,
        )
        j_r = m_r * (3.0 * r_m**2 + len_m**2) / 12.0
        mass = (
            m_e * np.eye(2)
            + m_r / 4.0 * np.array([[1.0, 1.0], [1.0, 1.0]])
            + j_r / la_m**2 * np.array([[1.0, -1.0], [-1.0, 1.0]])
        )
        minv = np.linalg.inv(mass)
        for index, name in _AS_GIVEN:
            c[index] = getattr(p, name)
        c[L.C_MI11], c[L.C_MI12], c[L.C_MI22] = minv[0, 0], minv[0, 1], minv[1, 1]
        c[L.C_KT1] = p.vca_force_constant_N_per_A * p.vca_coil_factor[0]
        c[L.C_KT2] = p.vca_force_constant_N_per_A * p.vca_coil_factor[1]
        c[L.C_GAP1], c[L.C_GAP2] = p.misalignment_mm
        c[L.C_KS0] = (
            4.0 / 3.0 * p.stamp_modulus_MPa / p.stamp_thickness_mm
            * math.sqrt(2.0 * p.print_roller_radius_mm) * self._strip_width_mm
        )
        e1 = on * p.runout_um / 1000.0
        c[L.C_E1] = e1
        c[L.C_E2] = p.runout_2x_ratio * e1
        c[L.C_ET] = p.runout_tilt_ratio * e1
        c[L.C_EI] = on * p.impression_runout_um / 1000.0
        c[L.C_XC] = p.flexure_span_mm / 2.0
        c[L.C_HALFW] = p.contact_width_mm / 2.0
        c[L.C_DRIFT] = on * p.temperature_drift_K_per_h / 3600.0
        c[L.C_AE] = p.web_modulus_MPa * p.web_width_mm * p.web_thickness_mm
        c[L.C_LSPAN] = p.span_length_mm / 1000.0
        c[L.C_RW] = p.winder_radius_mm / 1000.0
        c[L.C_ER] = on * p.rewind_eccentricity_um * 1e-6
        c[L.C_VREF] = p.web_speed_mm_per_s / 1000.0
        return c

    # ------------------------------------------------------------------------------- protocol
    def reset(self, *, seed: int | None = None, u0_V: np.ndarray | None = None) -> np.ndarray:
        """Restart at the static equilibrium of ``u0_V`` (default ``params.initial_command_V``).

        Parameters
        ----------
        seed : int, optional
            Re-seed the generator (new runout phases and noise); ``None`` continues the stream.
        u0_V : array_like, shape (2,), optional
            Command whose equilibrium is the start, V.

        Returns
        -------
        ndarray, shape (2,)
            The first load-cell reading (inner, outer), N.
        """
        u0 = np.array(self.params.initial_command_V if u0_V is None else u0_V, dtype=float)
        u0 = self._validated_command(u0, "u0_V")
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = self._rng
        self._c[L.C_VREF] = self.params.web_speed_mm_per_s / 1000.0  # undo set_web_setpoints
        self._c[L.C_TREF] = self.params.web_tension_N
        phases = rng.uniform(0.0, 2.0 * math.pi, size=8)
        self._c[L.C_PH1], self._c[L.C_PH2], self._c[L.C_PHT], self._c[L.C_PHI] = phases[:4]
        self._c[L.C_PHR] = phases[4]
        s = np.zeros(self._n_state)
        w = L.Q0 + self.params.n_strips
        s[w + L.THETA_P], s[w + L.THETA_I], s[w + L.THETA_R] = phases[5:8]
        self._s = static_equilibrium(s, u0, self._c, self._xs)
        on = 1.0 if self.params.disturbances else 0.0
        self._torque_dist = on * self.params.rewind_torque_noise_N_m * float(rng.standard_normal())
        self._faults = []
        _, r1, r2 = reference.derivative(
            self._s, 1e3, u0, self._s[[L.I1, L.I2]], self._c, self._xs, np.zeros(L.N_DIST)
        )
        self._contact_N = np.array([r1, r2])
        self._last_u = u0
        self._pending_u = [u0.copy() for _ in range(self.params.command_delay_periods)]
        self._filtered_N = None
        return self._read_loadcells(self._contact_N, self.params.web_tension_N)

    def step(self, u: np.ndarray) -> np.ndarray:
        """Hold ``u`` for one control period and return the load-cell reading.

        Parameters
        ----------
        u : array_like, shape (2,)
            Command voltages (inner, outer), V; clipped to ``input_limits_V`` like the amplifier.

        Returns
        -------
        ndarray, shape (2,)
            Load-cell forces (inner, outer), N: period mean plus wrap load, zero drift, noise, then
            quantised to ``loadcell_resolution_N``.

        Raises
        ------
        ValueError
            For a wrong shape or a non-finite value; the state is then unchanged.
        """
        u = self._validated_command(u, "u")
        u = np.clip(u, self.input_limits_V[:, 0], self.input_limits_V[:, 1])
        if self._pending_u:
            # the controller's I/O latency: this period the amplifier gets an older command
            self._pending_u.append(u)
            u = self._pending_u.pop(0)
        p = self.params
        on = 1.0 if p.disturbances else 0.0
        z = self._rng.standard_normal(4)
        self._d[L.D_TENSION_NOISE] = on * p.tension_sensor_noise_N * z[2]
        self._d[L.D_REWIND_TORQUE] = self._torque_dist
        if self.backend == "numba":
            _step_period_numba(
                self._s, u, self._c, self._xs, self._d, p.substeps_per_period,
                p.control_period_s, self._work, self._out,
            )
            out = self._out
        else:
            self._s, out = reference.step_period(
                self._s, u, self._c, self._xs, self._d, p.substeps_per_period, p.control_period_s
            )
        a = self._ou_decay
        self._torque_dist = a * self._torque_dist + on * p.rewind_torque_noise_N_m * math.sqrt(
            1.0 - a * a
        ) * z[3]
        if out[L.O_MAX_ABS_Y] > p.flexure_range_mm and "stroke_limit" not in self._faults:
            self._faults.append("stroke_limit")
        self._contact_N = np.array([out[L.O_R1], out[L.O_R2]])
        self._last_u = u
        return self._read_loadcells(self._contact_N, float(out[L.O_TENSION]), z[:2])

    # ----------------------------------------------------------------------------- diagnostics
    def _read_loadcells(
        self, contact_N: np.ndarray, tension_N: float, z: np.ndarray | None = None
    ) -> np.ndarray:
        p = self.params
        on = 1.0 if p.disturbances else 0.0
        if z is None:
            z = self._rng.standard_normal(2)
        dtheta = self._temperature_offset_K()
        wrap = on * (tension_N - p.web_tension_N) * self._sin_half_wrap
        drift = on * np.asarray(p.loadcell_zero_drift_N_per_K) * dtheta
        signal = contact_N + wrap + drift
        if p.loadcell_filter_time_constant_s > 0.0:
            # conditioning low-pass, started settled at reset, pole exp(-T / tau) per period
            if self._filtered_N is None:
                self._filtered_N = signal.copy()
            else:
                a = self._filter_pole
                self._filtered_N = a * self._filtered_N + (1.0 - a) * signal
            signal = self._filtered_N.copy()
        y = signal + on * p.loadcell_noise_N * z
        res = p.loadcell_resolution_N
        if res > 0.0:
            y = np.round(y / res) * res
        return y

    def _temperature_offset_K(self) -> float:
        w = L.Q0 + self.params.n_strips
        return float(self._c[L.C_THETA0] + self._c[L.C_DRIFT] * self._s[w + L.TIME])

    def _strips(self) -> tuple[np.ndarray, np.ndarray]:
        s, c, xs = self._s, self._c, self._xs
        ds, _, _ = reference.derivative(
            s, 1e3, self._last_u, s[[L.I1, L.I2]], c, xs, np.zeros(L.N_DIST)
        )
        w = L.Q0 + xs.shape[0]
        lam = xs / c[L.C_LA]
        xi = (xs - c[L.C_XC]) / c[L.C_HALFW]
        gap = c[L.C_GAP1] + (c[L.C_GAP2] - c[L.C_GAP1]) * lam
        delta = (
            s[L.Y1] + (s[L.Y2] - s[L.Y1]) * lam - gap
            - reference.runout_mm(s[w + L.THETA_P], s[w + L.THETA_I], xi, c)
        )
        rate = s[L.V1] + (s[L.V2] - s[L.V1]) * lam
        ks = c[L.C_KS0] * (1.0 + c[L.C_ALPHA_E] * self._temperature_offset_K())
        force, _ = reference.strip_forces(delta, rate, s[L.Q0 : L.Q0 + xs.shape[0]], ks, c)
        return force, delta

    def pressure_profile_MPa(self) -> np.ndarray:
        """Mean contact pressure of each strip across the width now, MPa.

        Strip ``s`` carries ``F_s`` over a Hertz-like contact length ``2 sqrt(2 R_p delta_s)``:
        ``p_s = F_s / (dw * 2 sqrt(2 R_p delta_s))`` (0 where the strip has lifted off).

        Returns
        -------
        ndarray, shape (n_strips,)
            From the inner to the outer edge.
        """
        force, delta = self._strips()
        dpos = np.maximum(delta, 0.0)
        length = 2.0 * np.sqrt(2.0 * self.params.print_roller_radius_mm * dpos)
        with np.errstate(divide="ignore", invalid="ignore"):
            p = np.where(dpos > 0.0, force / (self._strip_width_mm * length), 0.0)
        return p

    def set_web_setpoints(
        self, speed_mm_per_s: float | None = None, tension_N: float | None = None
    ) -> None:
        """Move the web transport's set points (speed and tension loops) from the next step on.

        :meth:`reset` restores ``params.web_speed_mm_per_s`` and ``params.web_tension_N``.  The
        load cells stay tared at ``params.web_tension_N``: a tension away from it shows as a
        wrap load in the reading (``docs/twin.md``).

        Parameters
        ----------
        speed_mm_per_s : float, optional
            Web speed set point, mm/s, in [0, 100] (0: standstill).
        tension_N : float, optional
            Web tension set point, N, in (0, 200].
        """
        if speed_mm_per_s is not None:
            v = float(speed_mm_per_s)
            if not (math.isfinite(v) and 0.0 <= v <= 100.0):
                raise ValueError(f"speed_mm_per_s must be in [0, 100] mm/s, got {speed_mm_per_s!r}")
            self._c[L.C_VREF] = v / 1000.0
        if tension_N is not None:
            f = float(tension_N)
            if not (math.isfinite(f) and 0.0 < f <= 200.0):
                raise ValueError(f"tension_N must be in (0, 200] N, got {tension_N!r}")
            self._c[L.C_TREF] = f

    @property
    def web_speed_mm_per_s(self) -> float:
        """The web's speed now (unwind surface speed), mm/s."""
        w = L.Q0 + self.params.n_strips
        return float(self._c[L.C_RW] * self._s[w + L.OMEGA_U] * 1000.0)

    @property
    def web_tension_N(self) -> float:
        """The web span tension now, N."""
        return float(self._s[L.Q0 + self.params.n_strips + L.TENSION])

    @property
    def initial_command_V(self) -> np.ndarray:
        """The command whose static equilibrium :meth:`reset` starts from, shape (2,), V."""
        return np.array(self.params.initial_command_V, dtype=float)

    @property
    def strip_positions_mm(self) -> np.ndarray:
        """Strip centres from the inner end of the roller, mm, shape (n_strips,)."""
        return self._xs.copy()

    @property
    def true_contact_force_N(self) -> np.ndarray:
        """Period-mean contact reactions at the two load cells, without wrap load or noise, N."""
        return self._contact_N.copy()

    @property
    def state(self) -> TwinState:
        """The true internal state (a snapshot)."""
        s = self._s
        w = L.Q0 + self.params.n_strips
        force, delta = self._strips()
        return TwinState(
            time_s=float(s[w + L.TIME]),
            displacement_mm=s[[L.Y1, L.Y2]].copy(),
            velocity_mm_per_s=s[[L.V1, L.V2]].copy(),
            current_A=s[[L.I1, L.I2]].copy(),
            contact_force_N=self._contact_N.copy(),
            strip_force_N=force,
            indentation_mm=delta,
            tension_N=float(s[w + L.TENSION]),
            web_speed_mm_per_s=float(self._c[L.C_RW] * s[w + L.OMEGA_U] * 1000.0),
            print_roller_angle_rad=float(s[w + L.THETA_P]),
            temperature_offset_K=self._temperature_offset_K(),
            faults=tuple(self._faults),
        )

    @property
    def faults(self) -> tuple[str, ...]:
        """Faults since the last reset."""
        return tuple(self._faults)

    def _validated_command(self, u: object, name: str) -> np.ndarray:
        try:
            arr = np.asarray(u, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be an array of 2 voltages, got {u!r}") from None
        if arr.shape != (2,):
            raise ValueError(f"{name} must have shape (2,) (inner, outer volts), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        return arr.copy()
