"""``NarxConfig``: the architecture and training settings of :class:`~flexmpc.ident.NarxNet`."""

from __future__ import annotations

from dataclasses import dataclass

from flexmpc._validate import check_bool, check_int, check_number
from flexmpc.errors import InputError

__all__ = ["NarxConfig", "TRAINING_MODES"]

#: Training objectives: the paper's one-step error, or the error over ``horizon_steps`` steps.
TRAINING_MODES = ("one_step", "multi_step")


@dataclass(frozen=True)
class NarxConfig:
    """Architecture and training of the NARX network (paper Sections II-A and III-B).

    Parameters
    ----------
    n_y : int
        Output lags (paper: 2).
    n_u : int
        Input lags (paper: 2).
    hidden : int
        Hidden tanh nodes (paper: 7).
    max_iter : int
        Levenberg-Marquardt iterations per restart.
    restarts : int
        Seeded random initialisations; the one with the lowest validation cost is kept.
    seed : int
        Seed of the initial weights.
    val_fraction : float
        Final (chronological) fraction of the data given to ``fit`` kept for early stopping; 0
        disables early stopping.
    max_fail : int
        Early stopping: iterations in a row without a new best validation cost.
    mu_init, mu_dec, mu_inc, mu_max : float
        Adaptive damping in the manner of MATLAB's ``trainlm``.
    min_grad : float
        Stop when the gradient norm of the (scaled) cost falls below this.
    training : {"one_step", "multi_step"}
        ``"one_step"``: the paper's one-step-ahead error (eq. 3).  ``"multi_step"``: after the
        one-step fit, Levenberg-Marquardt on the stacked errors of ``horizon_steps``-step
        predictions (outputs fed back), started from the one-step weights.
    horizon_steps : int
        Prediction horizon of ``"multi_step"`` training and of the multi-step metric (paper P = 7).
    horizon_stride : int
        Multi-step training uses every ``horizon_stride``-th start of a horizon window.
    multi_step_max_iter : int
        Levenberg-Marquardt iterations of the multi-step stage.
    gram_float32 : bool
        Form the large products behind ``J'J`` of the one-step fit in float32 (about three
        times faster; residuals, costs and ``J'r`` stay float64, so every accepted step still
        lowers the exact cost).
    blas_threads : int
        BLAS threads during training.  The products have only ~80 columns, so threads gain
        little and contend badly on a busy machine; one thread is the default.
    """

    # Declarations alike in shape to the other settings classes' fields (deliberate: data).
    n_y: int = 2
    n_u: int = 2
    hidden: int = 7
    max_iter: int = 150
    restarts: int = 3
    seed: int = 0
    val_fraction: float = 0.15
    max_fail: int = 6
    mu_init: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    min_grad: float = 1e-7
    training: str = "one_step"
    horizon_steps: int = 7
    horizon_stride: int = 4
    multi_step_max_iter: int = 60
    gram_float32: bool = True
    blas_threads: int = 1

    def __post_init__(self) -> None:
        check_int("n_y", self.n_y, 1, 20)
        check_int("n_u", self.n_u, 1, 20)
        check_int("hidden", self.hidden, 1, 200)
        check_int("max_iter", self.max_iter, 0, 100_000)
        check_int("restarts", self.restarts, 1, 100)
        check_int("seed", self.seed, 0, 2**63 - 1)
        check_number("val_fraction", self.val_fraction, 0.0, 0.5, low_open=False)
        check_int("max_fail", self.max_fail, 1, 10_000)
        check_number("mu_init", self.mu_init, 0.0, 1e20, low_open=True)
        check_number("mu_dec", self.mu_dec, 0.0, 0.999, low_open=True)
        check_number("mu_inc", self.mu_inc, 1.001, 1e6, low_open=False)
        check_number("mu_max", self.mu_max, 0.0, 1e30, low_open=True)
        check_number("min_grad", self.min_grad, 0.0, 1e10, low_open=False)
        if self.training not in TRAINING_MODES:
            raise InputError(f"training must be one of {TRAINING_MODES}, got {self.training!r}")
        check_int("horizon_steps", self.horizon_steps, 1, 200)
        check_int("horizon_stride", self.horizon_stride, 1, 1000)
        check_int("multi_step_max_iter", self.multi_step_max_iter, 0, 100_000)
        check_int("blas_threads", self.blas_threads, 1, 256)
        check_bool("gram_float32", self.gram_float32)

    @property
    def max_lag(self) -> int:
        """``max(n_y, n_u)``: the samples before the first predictable one."""
        return max(self.n_y, self.n_u)

    @property
    def n_in(self) -> int:
        """Length of the feature vector, ``2 n_y + 2 n_u``."""
        return 2 * self.n_y + 2 * self.n_u

    @property
    def n_weights(self) -> int:
        """Number of weights and biases, ``hidden (n_in + 1) + 2 (hidden + 1)``."""
        return self.hidden * (self.n_in + 1) + 2 * (self.hidden + 1)
