"""``FlexurePrinterEnv``: the digital twin as a Gymnasium environment."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from flexmpc._validate import check_int, check_number
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.plant.spec import PlantSpec, resolve_plant
from flexmpc.sim.references import Reference, make_reference

__all__ = ["FlexurePrinterEnv", "OBSERVATION_NAMES", "ACTION_TYPES", "MAX_EPISODE_STEPS"]

#: The entries of the observation vector, in order (units in the names).
OBSERVATION_NAMES = (
    "force_inner_N",
    "force_outer_N",
    "ref_inner_N",
    "ref_outer_N",
    "u_inner_V",
    "u_outer_V",
)
#: Bound of the force entries of the observation, N.
FORCE_BOUND_N = 200.0
#: ``action_type`` values: commands scaled to [-1, 1], or the command voltages themselves.
ACTION_TYPES = ("normalized", "voltage")
#: Most steps of an episode: the set points of every step are computed at construction, 16
#: bytes a step, so an episode takes at most 16 MB (10,000 s at the default 10 ms period).
MAX_EPISODE_STEPS = 1_000_000


class FlexurePrinterEnv(gymnasium.Env):
    """The flexure-based printing module's twin as a Gymnasium environment.

    Registered as ``flexmpc/FlexurePrinter-v0`` by ``import flexmpc.gym``, so
    ``gymnasium.make("flexmpc.gym:flexmpc/FlexurePrinter-v0")`` needs no import beforehand.
    One step is one control period of the twin (10 ms by default).

    **Observation** (``Box``, float32, shape (6,)), at period ``k``:

    ====  ==================  ==========================================================
    0     ``force_inner_N``   load-cell reading ``y(k)``, inner end, N
    1     ``force_outer_N``   load-cell reading ``y(k)``, outer end, N
    2     ``ref_inner_N``     set point ``r(k+1)`` the next reading is scored on, inner, N
    3     ``ref_outer_N``     set point ``r(k+1)``, outer end, N
    4     ``u_inner_V``       last command applied ``u(k-1)``, inner VCA, V
    5     ``u_outer_V``       last command applied ``u(k-1)``, outer VCA, V
    ====  ==================  ==========================================================

    Forces lie in [-200, 200] N (readings beyond are clipped to it; the two voice coils push at
    most about 85 N together, and bang-bang commands on the nominal twin read at most 46 N), set
    points in [0, 100] N and commands within the plant's command limits.  After :meth:`reset` the last command is the one whose static
    equilibrium the twin starts from (``initial_command_V``, default (4.75, 1.0) V).

    **Action** (``Box``, float32, shape (2,)): the two command voltages (inner, outer).  With
    ``action_type="normalized"`` (the default) an action in [-1, 1] maps linearly onto the
    plant's command range (``command_min_V`` .. ``command_max_V``, default [0, 7] V inner and
    [-3, 4] V outer); with ``"voltage"`` the action is the command in V, bounded by that range.

    **Reward** of the step from ``k`` to ``k+1``:
    ``-sum((y(k+1) - r(k+1))**2) - move_penalty * sum((u(k) - u(k-1))**2)``, forces in N and
    commands in V (so the first term is in N²).

    **Termination**: ``terminated`` when the twin reports a fault (an end beyond the flexure's
    stroke, ``"stroke_limit"``), ``truncated`` after ``episode_steps`` steps.  ``info`` holds
    ``time_s``, ``faults``, ``true_force_N`` (the contact force without noise) and
    ``command_V`` (the command applied, V).  :meth:`step` before the first :meth:`reset`, or
    after a step that returned ``terminated`` or ``truncated``, raises
    :class:`gymnasium.error.ResetNeeded` (what Gymnasium's order-enforcing wrapper raises for a
    step before reset, so the environment behaves the same made directly or by
    ``gymnasium.make``); a twin past its stroke is never stepped on.

    Every bad argument (a value out of range, a wrong type, ``True`` for a number) raises
    :class:`~flexmpc.errors.InputError` naming the parameter.

    Parameters
    ----------
    plant : PlantParams, str, Path or mapping, optional
        The plant, in any form :func:`flexmpc.plant.spec.resolve_plant` takes: a variant name
        (``"fast"``, ``"calibrated"``), a TOML file with a ``[plant]`` table, a mapping of
        parameters over a variant, or ``PlantParams`` (default: the nominal twin).
    reference : Reference or str, optional
        Set-point profile: a :class:`~flexmpc.sim.Reference`, a name (``"step"``, ``"ramp"``,
        ``"sine"``, ``"constant"``) or a ``.csv`` profile (default ``"step"``).
    episode_s : float, optional
        Episode length, s (default: the reference's length; 10 s for ``"step"``); at most
        :data:`MAX_EPISODE_STEPS` control periods.
    action_type : {"normalized", "voltage"}
    move_penalty : float
        Weight of the squared command change in the reward, N²/V² (default 0.01).
    render_mode : None
        No rendering.

    Notes
    -----
    ``reset(seed=s)`` seeds the environment's generator, which draws the twin's seed (noise
    and runout phases): the same seed and actions give the same episode.  ``reset`` without a
    seed continues from the generator's state.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        plant: PlantSpec = None,
        reference: Reference | str | None = None,
        episode_s: float | None = None,
        action_type: str = "normalized",
        move_penalty: float = 0.01,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if render_mode is not None:
            raise InputError(f"render_mode {render_mode!r}: this environment does not render",
                             param="render_mode")
        if not isinstance(action_type, str) or action_type not in ACTION_TYPES:
            raise InputError(f"action_type {action_type!r} is not one of {', '.join(ACTION_TYPES)}",
                             param="action_type")
        move_penalty = check_number("move_penalty", move_penalty, 0.0)
        self.params = _plant_params(plant)
        self.reference = _reference(reference)
        self.action_type = action_type
        self.move_penalty = move_penalty
        self._twin = FlexurePrinterTwin(self.params, seed=0)
        self.control_period_s = float(self._twin.control_period_s)
        max_s = MAX_EPISODE_STEPS * self.control_period_s
        if episode_s is None:
            length = float(self.reference.duration_s)
            if not length <= max_s:
                raise InputError(
                    f"reference lasts {length:g} s, longer than an episode may be ({max_s:g} s: "
                    f"{MAX_EPISODE_STEPS} steps of {self.control_period_s:g} s); give episode_s",
                    param="reference")
        else:
            try:
                length = check_number("episode_s", episode_s, 0.0, max_s, low_open=True)
            except InputError as exc:
                raise InputError(
                    f"{exc} (s: an episode has at most {MAX_EPISODE_STEPS} steps of "
                    f"{self.control_period_s:g} s, their set points held in memory)",
                    param="episode_s") from None
        self.episode_steps = min(MAX_EPISODE_STEPS,
                                 max(1, int(round(length / self.control_period_s))))
        self.render_mode = None

        self._u_lo = np.asarray(self.params.command_min_V, dtype=float)
        self._u_hi = np.asarray(self.params.command_max_V, dtype=float)
        if action_type == "normalized":
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(
                self._u_lo.astype(np.float32), self._u_hi.astype(np.float32), dtype=np.float32
            )
        f = FORCE_BOUND_N
        low = np.array([-f, -f, 0.0, 0.0, *self._u_lo], dtype=np.float32)
        high = np.array([f, f, 100.0, 100.0, *self._u_hi], dtype=np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        # the set points of every step of an episode, r(1) ... r(episode_steps)
        t = self.control_period_s * np.arange(1, self.episode_steps + 1)
        self._refs_N = np.clip(self.reference.values_N(t), 0.0, 100.0)
        self._k = 0
        self._y = np.zeros(2)
        self._u_last = np.asarray(self.params.initial_command_V, dtype=float)
        self._started = self._over = False

    # -------------------------------------------------------------------------------- API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at the twin's initial equilibrium.

        Parameters
        ----------
        seed : int, optional
            Seeds the environment's generator (and so the twin's noise and runout).
        options : dict, optional
            ``{"u0_V": (inner, outer)}``: start at the equilibrium of this command, V, instead
            of the plant's ``initial_command_V``.

        Returns
        -------
        observation : ndarray, shape (6,), float32
        info : dict
        """
        if seed is not None:
            check_int("seed", seed, 0, 2**64 - 1)
        if options is not None and not isinstance(options, dict):
            raise InputError(f"options must be a dict or None, got {type(options).__name__}",
                             param="options")
        options = dict(options or {})
        u0 = options.pop("u0_V", None)
        if options:
            raise InputError(f"reset options {sorted(map(str, options))} are unknown; allowed: "
                             "u0_V", param="options")
        u0 = self.params.initial_command_V if u0 is None else u0
        allowed = (f"reset option u0_V must be 2 commands within {self._u_lo.tolist()} .. "
                   f"{self._u_hi.tolist()} V")
        u0 = _numbers(u0, allowed)
        if u0.shape != (2,) or not np.all((u0 >= self._u_lo) & (u0 <= self._u_hi)):
            raise InputError(f"{allowed}, got {u0.tolist()}", param="u0_V")
        super().reset(seed=seed)
        twin_seed = int(self.np_random.integers(0, 2**63 - 1))
        self._y = np.asarray(self._twin.reset(seed=twin_seed, u0_V=u0), dtype=float)
        self._u_last = u0.copy()
        self._k = 0
        self._started, self._over = True, False
        return self._observation(), self._info()

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one control period.

        Parameters
        ----------
        action : array_like, shape (2,)
            In :attr:`action_space` (values outside it are clipped to it).

        Returns
        -------
        observation : ndarray, shape (6,), float32
        reward : float
        terminated : bool
            The twin reported a fault.
        truncated : bool
            The episode reached ``episode_steps``.
        info : dict

        Raises
        ------
        gymnasium.error.ResetNeeded
            Before the first :meth:`reset`, or after a step that ended the episode.
        InputError
            ``action`` is not 2 finite numbers.
        """
        if not self._started:
            raise ResetNeeded("step() before reset(): call reset() first")
        if self._over:
            raise ResetNeeded("step() after the episode ended (terminated or truncated): call "
                              "reset() first")
        u = self.command_V(action)
        r = self._refs_N[self._k]
        faults_before = len(self._twin.faults)
        self._y = np.asarray(self._twin.step(u), dtype=float)
        du = u - self._u_last
        reward = -float(np.sum((self._y - r) ** 2)) - self.move_penalty * float(np.sum(du * du))
        self._u_last = u
        self._k += 1
        terminated = len(self._twin.faults) > faults_before
        truncated = self._k >= self.episode_steps and not terminated
        self._over = terminated or truncated
        return self._observation(), reward, terminated, truncated, self._info()

    def command_V(self, action: np.ndarray) -> np.ndarray:
        """The command voltages, V, shape (2,), that ``action`` stands for (clipped to range)."""
        a = _numbers(action, "action must be 2 finite numbers")
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise InputError(f"action must be 2 finite numbers, got {a.tolist()}", param="action")
        if self.action_type == "normalized":
            a = np.clip(a, -1.0, 1.0)
            return self._u_lo + 0.5 * (a + 1.0) * (self._u_hi - self._u_lo)
        return np.clip(a, self._u_lo, self._u_hi)

    def action_for(self, u_V: np.ndarray) -> np.ndarray:
        """The action that stands for the command ``u_V`` (V, shape (2,)): the inverse of
        :meth:`command_V`, float32, in :attr:`action_space`."""
        u = _numbers(u_V, "u_V must be 2 commands, V")
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise InputError(f"u_V must be 2 finite commands, V, got {u.tolist()}", param="u_V")
        u = np.clip(u, self._u_lo, self._u_hi)
        if self.action_type == "normalized":
            u = 2.0 * (u - self._u_lo) / (self._u_hi - self._u_lo) - 1.0
        return np.clip(u.astype(np.float32), self.action_space.low, self.action_space.high)

    @property
    def twin(self) -> FlexurePrinterTwin:
        """The twin underneath (for its true state; stepping it directly breaks the episode)."""
        return self._twin

    # --------------------------------------------------------------------------- helpers
    def _observation(self) -> np.ndarray:
        r = self._refs_N[min(self._k, self.episode_steps - 1)]
        y = np.clip(self._y, -FORCE_BOUND_N, FORCE_BOUND_N)
        return np.concatenate([y, r, self._u_last]).astype(np.float32)

    def _info(self) -> dict[str, Any]:
        return {
            "time_s": self._k * self.control_period_s,
            "faults": self._twin.faults,
            "true_force_N": self._twin.true_contact_force_N,
            "command_V": self._u_last.copy(),
        }


def _numbers(value: Any, allowed: str) -> np.ndarray:
    """``value`` as a float array if it holds real numbers (not bools, not text), else an
    :class:`InputError` ``"<allowed>, got <value>"`` (``allowed`` starts with the parameter)."""
    try:
        a = np.asarray(value)
        ok = a.dtype.kind in "iuf"
        a = a.astype(float) if ok else a
    except (TypeError, ValueError):
        ok = False
    if not ok:
        shown = repr(value) if len(repr(value)) <= 80 else repr(value)[:77] + "..."
        raise InputError(f"{allowed}, got {shown}", param=allowed.split(" ", 1)[0])
    return a


def _plant_params(plant: PlantSpec) -> PlantParams:
    return resolve_plant(plant, option="plant")


def _reference(reference: Reference | str | None) -> Reference:
    if reference is None:
        return make_reference("step")
    if isinstance(reference, Reference):
        return reference
    if isinstance(reference, str):
        return make_reference(reference)
    raise InputError(
        f"reference must be a Reference or a name (step, ramp, sine, constant, a .csv path), "
        f"got {type(reference).__name__}"
    )
