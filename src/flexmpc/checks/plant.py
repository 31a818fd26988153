"""``check_plant``: what every ``Plant`` must do."""

from __future__ import annotations

import numpy as np

from flexmpc.checks._require import ConformanceError, require

__all__ = ["check_plant"]


def check_plant(plant, *, n_steps: int = 50, seed: int = 123) -> None:
    """Check that ``plant`` honours the ``Plant`` protocol.

    Checks: attributes and shapes; commands inside the limits give finite readings; the same seed
    gives the same readings and ``reset`` really resets; a NaN, infinite or wrongly shaped command
    is refused with ``ValueError`` and leaves the state unchanged (the next reading equals that of
    a plant that never saw the bad command).

    Parameters
    ----------
    plant : Plant
    n_steps : int
        Steps per trial.
    seed : int

    Raises
    ------
    ConformanceError
        (an ``AssertionError``, raised explicitly: ``python -O`` checks as much)
        Naming the first property that does not hold.
    """
    for attr in ("control_period_s", "input_names", "output_names", "input_limits_V"):
        require(hasattr(plant, attr), f"plant has no attribute {attr!r}")
    require(float(plant.control_period_s) > 0, "control_period_s must be positive")
    require(len(plant.input_names) == 2 and len(plant.output_names) == 2, "two inputs, two outputs")
    lim = np.asarray(plant.input_limits_V, dtype=float)
    require(lim.shape == (2, 2), f"input_limits_V must have shape (2, 2), got {lim.shape}")
    require(np.all(lim[:, 0] < lim[:, 1]), "input_limits_V rows must be [min, max] with min < max")

    rng = np.random.default_rng(seed)
    lo = np.maximum(lim[:, 0], np.mean(lim, axis=1) - 0.5)
    hi = np.minimum(lim[:, 1], np.mean(lim, axis=1) + 0.5)
    commands = rng.uniform(lo, hi, size=(n_steps, 2))

    def trial() -> np.ndarray:
        y0 = np.asarray(plant.reset(seed=seed), dtype=float)
        require(y0.shape == (2,), f"reset must return shape (2,), got {y0.shape}")
        require(np.all(np.isfinite(y0)), "reset returned a non-finite reading")
        ys = [y0]
        for u in commands:
            y = np.asarray(plant.step(u), dtype=float)
            require(y.shape == (2,), f"step must return shape (2,), got {y.shape}")
            require(np.all(np.isfinite(y)), f"step({u}) returned a non-finite reading {y}")
            ys.append(y)
        return np.array(ys)

    first = trial()
    second = trial()
    require(np.array_equal(first, second), "same seed and commands must give identical readings")

    # bad commands are refused and leave the state unchanged
    bad_commands = (
        np.array([np.nan, 1.0]),
        np.array([1.0, np.inf]),
        np.array([-np.inf, 0.0]),
        np.zeros(3),
        np.zeros((2, 1)),
        np.array(1.0),
    )
    plant.reset(seed=seed)
    half = n_steps // 2
    for u in commands[:half]:
        plant.step(u)
    for bad in bad_commands:
        try:
            plant.step(bad)
        except ValueError:
            pass
        else:
            raise ConformanceError(f"step({bad!r}) must raise ValueError")
    rest = np.array([plant.step(u) for u in commands[half:]])
    require(np.array_equal(rest, first[half + 1 :]), "a refused command changed the plant's state")
