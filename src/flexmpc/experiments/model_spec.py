"""The identified model as plain arrays for the worker processes, and the identification's
settings."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexmpc.experiments.config import ReproduceConfig
from flexmpc.ident import MinMaxScaler, NarxConfig, NarxNet

__all__ = ["ModelSpec", "resolve_model", "narx_config"]


@dataclass(frozen=True)
class ModelSpec:
    """An identified ``NarxNet`` as plain arrays, for shipping to worker processes.

    Workers rebuild the network with :meth:`to_model`; only this module has to be importable to
    unpickle it (no class of the identification package travels).

    Attributes
    ----------
    config : dict
        The ``NarxConfig`` fields.
    w1, b1, w2, b2 : ndarray
        Weights and biases, scaled units.
    u_min_V, u_max_V, y_min_N, y_max_N : ndarray, shape (2,)
        The scaling ranges.
    """
    config: dict
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    u_min_V: np.ndarray
    u_max_V: np.ndarray
    y_min_N: np.ndarray
    y_max_N: np.ndarray

    @classmethod
    def from_model(cls, model: Any) -> ModelSpec:
        """The spec of a fitted ``NarxNet``."""
        w1, b1, w2, b2 = (np.array(a, dtype=float) for a in model.weights_)
        sc = model.scaler_
        return cls(dataclasses.asdict(model.config), w1, b1, w2, b2,
                   np.array(sc.u_min_), np.array(sc.u_max_), np.array(sc.y_min_),
                   np.array(sc.y_max_))

    def to_model(self) -> Any:
        """The ``NarxNet`` again."""
        scaler = MinMaxScaler.from_ranges(self.u_min_V, self.u_max_V, self.y_min_N, self.y_max_N)
        return NarxNet.from_weights(NarxConfig(**self.config), (self.w1, self.b1, self.w2, self.b2),
                                    scaler)


def resolve_model(model: Any) -> Any:
    """A ``NarxNet`` from a :class:`ModelSpec` (anything else is returned as it is)."""
    return model.to_model() if isinstance(model, ModelSpec) else model


def narx_config(config: ReproduceConfig) -> Any:
    """The ``NarxConfig`` of the identification: the package defaults, seeded, with the
    restarts and iterations of ``config`` where it sets them."""

    changes: dict[str, Any] = {"seed": config.seed}
    if config.ident_restarts is not None:
        changes["restarts"] = config.ident_restarts
    if config.ident_max_iter is not None:
        changes["max_iter"] = config.ident_max_iter
    return dataclasses.replace(NarxConfig(), **changes)
