"""The NN-MPC's estimator: the network in use and the disturbance estimate, updated each period
from the one-step prediction error (Algorithm 1 lines 10-12, and the full online update)."""

from __future__ import annotations

import numpy as np

from flexmpc.control import kernels as K
from flexmpc.narx import NarxWeights

__all__ = ["DisturbanceEstimator"]


class DisturbanceEstimator:
    """The network in use, the output bias or input offset, and the online weight update.

    Parameters
    ----------
    weights : NarxWeights
        The identified network (copied; :meth:`reset` restores it).
    bias_gain : float
        Gain ``g`` of the update from the one-step error ``e = y_s(k) - yhat_s(k)`` (0: none).
    input_model : bool
        ``False``: ``b2 <- b2 + g e`` (output bias, the paper); ``True``: an input offset
        ``d <- d + g G^-1 e`` added to every command the network sees.
    gain_inv : ndarray, shape (2, 2)
        ``G^-1``, the inverse static input gain (identity for the output bias).
    offset_to_bias : ndarray, shape (2, 2), optional
        ``G``, the static input gain: the part ``delta`` of an input-offset correction that
        would take the network's input beyond its box goes into the output bias as
        ``G delta`` (the paper's output-bias update, with the same gain, for that part of the
        error; default identity).
    online_rate : float
        Step of the per-sample gradient update of every weight (0: none).
    offset_bound_s : ndarray, shape (2,), optional
        The largest |input offset| per channel, scaled (default: unbounded); the NN-MPC passes
        the span of the command box, the largest offset the actuators can compensate.

    Attributes
    ----------
    w1, b1, w2, b2 : ndarray
        The network in use (updated in place).
    offset_s : ndarray, shape (2,)
        The input-offset estimate ``d``, scaled units (zeros with the output bias).
    """

    def __init__(self, weights: NarxWeights, *, bias_gain: float, input_model: bool,
                 gain_inv: np.ndarray, online_rate: float,
                 offset_bound_s: np.ndarray | None = None,
                 offset_to_bias: np.ndarray | None = None):
        self.weights = weights
        self.bias_gain = float(bias_gain)
        self.input_model = bool(input_model)
        self.gain_inv = np.array(gain_inv, dtype=float)
        self.offset_to_bias = (np.eye(2) if offset_to_bias is None
                               else np.array(offset_to_bias, dtype=float))
        #: maps an output-bias change back to the input offset it stands in for
        self.bias_to_offset = np.linalg.inv(self.offset_to_bias)
        self.online_rate = float(online_rate)
        self.w1, self.b1 = weights.w1.copy(), weights.b1.copy()
        self.w2, self.b2 = weights.w2.copy(), weights.b2.copy()
        self.offset_s = np.zeros(2)
        self.offset_bound_s = (np.full(2, np.inf) if offset_bound_s is None
                               else np.array(offset_bound_s, dtype=float))
        self._adapt = self.bias_gain > 0
        self._online = self.online_rate > 0
        #: the features of the last prediction (the online update's input)
        self.x_last = np.zeros(weights.w1.shape[1])
        #: the online update's hidden-layer buffer
        self.hidden_buffer = np.zeros(weights.hidden)

    @property
    def network(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(w1, b1, w2, b2)`` in use (the arrays themselves)."""
        return self.w1, self.b1, self.w2, self.b2

    def reset(self) -> None:
        """Restore the identified weights; clear the offset estimate."""
        w = self.weights
        self.w1[:], self.b1[:], self.w2[:], self.b2[:] = w.w1, w.b1, w.w2, w.b2
        self.offset_s[:] = 0.0

    def update(self, y_s: np.ndarray, pred_s: np.ndarray, at_limit: np.ndarray,
               u_last_s: np.ndarray) -> None:
        """Correct by the error of the last one-step prediction ``pred_s`` of ``y_s`` (scaled).

        ``at_limit`` (2,) is nonzero for each channel whose command (the one the prediction was
        made with) sat at a limit: there the estimate does not grow (anti-windup).
        ``u_last_s`` (2,) is that command, scaled: the input offset never takes the network's
        input beyond its box further than it already is, and the rest of the correction goes
        into the output bias (:func:`flexmpc.control.kernels.disturbance_update`).
        """
        if self._online:
            K.online_weight_step(self.w1, self.b1, self.w2, self.b2, self.x_last, y_s,
                                 self.online_rate, self.hidden_buffer)
        if self._adapt:
            K.disturbance_update(self.b2, self.offset_s, self.gain_inv, self.offset_to_bias,
                                 y_s, pred_s,
                                 self.bias_gain, self.input_model, at_limit, self.weights.b2,
                                 self.offset_bound_s, u_last_s)

    def record(self, x_s: np.ndarray) -> None:
        """Keep the features of the prediction just made (for the online update)."""
        if self._online:
            self.x_last[:] = x_s
