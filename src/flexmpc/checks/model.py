"""``check_model``: what every identified NARX model (``NarxNet`` and look-alikes) must do."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc.checks._require import ConformanceError, require

__all__ = ["check_model"]


def _record(model: Any, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Commands inside the training range held in short pulses, forces by the model itself."""
    sc = model.scaler_
    lag = model.max_lag
    levels = rng.uniform(sc.u_min_, sc.u_max_, size=(n // 10 + 1, 2))
    u = np.repeat(levels, 10, axis=0)[:n]
    y0 = rng.uniform(sc.y_min_, sc.y_max_, size=(1, 2)).repeat(lag, axis=0)
    y = model.simulate(u, y0)
    y = y + rng.normal(scale=0.01 * (sc.y_max_ - sc.y_min_), size=y.shape)
    return u, y


def check_model(model: Any, *, n_samples: int = 60, seed: int = 0, check_io: bool = True) -> None:
    """Check that a fitted model honours the ``NarxNet`` interface the controllers rely on.

    Checks: learned attributes and their shapes (``w1_`` (hidden, n_in) with
    ``n_in = 2 n_y + 2 n_u``, ``b1_``, ``w2_`` (2, hidden), ``b2_``; ``scaler_`` ranges of shape
    (2,) with max > min); scaling maps the ranges onto [-1, 1] and back; ``predict`` has shape
    (n - max_lag, 2), is deterministic and equals eq. (2) on the documented feature layout;
    ``simulate`` starts with ``y0`` and agrees with ``predict`` on its own outputs;
    ``jacobian_inputs`` (and ``jacobian_weights`` if offered) match central finite differences;
    a NaN command is refused with ``ValueError``; ``save``/``load`` (if offered and
    ``check_io``) round-trip to identical predictions.

    Parameters
    ----------
    model : NarxNet or look-alike, fitted
    n_samples : int
        Length of the synthetic record the checks use.
    seed : int
    check_io : bool
        Also check the file round trip (writes to a temporary directory).

    Raises
    ------
    ConformanceError
        (an ``AssertionError``, raised explicitly: ``python -O`` checks as much)
        Naming the first property that does not hold.
    """
    for attr in ("w1_", "b1_", "w2_", "b2_", "scaler_", "n_y", "n_u", "max_lag"):
        require(hasattr(model, attr), f"model has no attribute {attr!r} (is it fitted?)")
    n_y, n_u = int(model.n_y), int(model.n_u)
    n_in = 2 * n_y + 2 * n_u
    require(model.max_lag == max(n_y, n_u), "max_lag must be max(n_y, n_u)")
    w1, b1, w2, b2 = (np.asarray(getattr(model, a)) for a in ("w1_", "b1_", "w2_", "b2_"))
    hidden = w1.shape[0]
    require(w1.shape == (hidden, n_in), f"w1_ must have shape (hidden, {n_in}), got {w1.shape}")
    require(b1.shape == (hidden,), f"b1_ must have shape ({hidden},), got {b1.shape}")
    require(w2.shape == (2, hidden), f"w2_ must have shape (2, {hidden}), got {w2.shape}")
    require(b2.shape == (2,), f"b2_ must have shape (2,), got {b2.shape}")
    for a, name in ((w1, "w1_"), (b1, "b1_"), (w2, "w2_"), (b2, "b2_")):
        require(np.all(np.isfinite(a)), f"{name} holds non-finite values")
    sc = model.scaler_
    for name in ("u_min_", "u_max_", "y_min_", "y_max_"):
        arr = np.asarray(getattr(sc, name))
        require(arr.shape == (2,), f"scaler_.{name} must have shape (2,), got {arr.shape}")
    require(np.all(sc.u_max_ > sc.u_min_) and np.all(sc.y_max_ > sc.y_min_), "ranges need max > min")
    np.testing.assert_allclose(
        model.scale_u(np.stack([sc.u_min_, sc.u_max_])), [[-1, -1], [1, 1]], atol=1e-12,
        err_msg="scale_u must map [u_min_, u_max_] onto [-1, 1]",
    )
    np.testing.assert_allclose(
        model.scale_y(np.stack([sc.y_min_, sc.y_max_])), [[-1, -1], [1, 1]], atol=1e-12,
        err_msg="scale_y must map [y_min_, y_max_] onto [-1, 1]",
    )
    probe = np.array([[sc.y_min_[0] + 0.3, sc.y_max_[1] - 0.2]])
    np.testing.assert_allclose(model.unscale_y(model.scale_y(probe)), probe, rtol=1e-12,
                               err_msg="unscale_y must invert scale_y")

    rng = np.random.default_rng(seed)
    u, y = _record(model, n_samples, rng)
    lag = model.max_lag
    pred = np.asarray(model.predict(u, y))
    require(pred.shape == (n_samples - lag, 2), f"predict shape {pred.shape}")
    require(np.all(np.isfinite(pred)), "predict returned non-finite values")
    require(np.array_equal(pred, model.predict(u, y)), "predict must be deterministic")
    k = lag + 3
    x = np.concatenate(
        [model.scale_y(y[k - j]) for j in range(1, n_y + 1)]
        + [model.scale_u(u[k - j]) for j in range(1, n_u + 1)]
    )
    expected = model.unscale_y(w2 @ np.tanh(w1 @ x + b1) + b2)
    np.testing.assert_allclose(pred[k - lag], expected, rtol=1e-10, atol=1e-10,
                               err_msg="predict must be eq. (2) on [y(k-1).., u(k-1)..]")

    sim = np.asarray(model.simulate(u, y[:lag]))
    require(sim.shape == u.shape, f"simulate shape {sim.shape}, expected {u.shape}")
    np.testing.assert_array_equal(sim[:lag], y[:lag], err_msg="simulate must start with y0")
    np.testing.assert_allclose(model.predict(u, sim), sim[lag:], rtol=1e-9, atol=1e-9,
                               err_msg="simulate must feed back its own one-step predictions")

    jac = np.asarray(model.jacobian_inputs(x))
    require(jac.shape == (2, n_in), f"jacobian_inputs shape {jac.shape}, expected (2, {n_in})")
    eps = 1e-6

    def out(xs: np.ndarray) -> np.ndarray:
        return w2 @ np.tanh(w1 @ xs + b1) + b2

    for i in range(n_in):
        e = np.zeros(n_in)
        e[i] = eps
        fd = (out(x + e) - out(x - e)) / (2 * eps)
        np.testing.assert_allclose(jac[:, i], fd, atol=1e-7,
                                   err_msg=f"jacobian_inputs column {i} disagrees with FD")
    if hasattr(model, "jacobian_weights"):
        jw = np.asarray(model.jacobian_weights(x))
        n_w = hidden * (n_in + 1) + 2 * (hidden + 1)
        require(jw.shape == (2, n_w), f"jacobian_weights shape {jw.shape}, expected (2, {n_w})")
        theta = np.concatenate([w1.ravel(), b1, w2.ravel(), b2])
        for p in rng.choice(n_w, size=min(12, n_w), replace=False):
            tp, tm = theta.copy(), theta.copy()
            tp[p] += eps
            tm[p] -= eps

            def net(t: np.ndarray) -> np.ndarray:
                a = hidden * n_in
                return (t[a + hidden : a + 3 * hidden].reshape(2, hidden)
                        @ np.tanh(t[:a].reshape(hidden, n_in) @ x + t[a : a + hidden])
                        + t[a + 3 * hidden :])

            np.testing.assert_allclose(jw[:, p], (net(tp) - net(tm)) / (2 * eps), atol=1e-7,
                                       err_msg=f"jacobian_weights column {p} disagrees with FD")

    bad = u.copy()
    bad[5, 0] = np.nan
    try:
        model.predict(bad, y)
    except ValueError:
        pass
    else:
        raise ConformanceError("predict must refuse a NaN command with ValueError")

    if check_io and hasattr(model, "save") and hasattr(type(model), "load"):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.npz"
            model.save(path)
            back = type(model).load(path)
        require(np.array_equal(back.predict(u, y), pred), "save/load must round-trip exactly")
