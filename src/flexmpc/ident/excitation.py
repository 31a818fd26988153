"""Excitation signals for identification: the paper's pulse train (Section III-B, Fig. 5)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from flexmpc.errors import InputError

__all__ = ["pulse_train", "PAPER_RANGES_V"]

#: The paper's per-channel command ranges, V: inner [4, 5.5], outer [0.5, 1.5].
PAPER_RANGES_V = ((4.0, 5.5), (0.5, 1.5))
#: Rounds of rejection sampling (each draws twice the pulses needed) before giving up.
MAX_REJECTION_ROUNDS = 20


def pulse_train(
    n_samples: int,
    *,
    period_s: float = 0.01,
    pulse_s: float = 1.0,
    ranges_V=PAPER_RANGES_V,
    seed: int | np.random.Generator | None = 0,
    accept: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """Pulses of random amplitude, each held ``pulse_s``, independently per channel.

    Parameters
    ----------
    n_samples : int
        Number of samples.
    period_s : float
        Sample period, s.
    pulse_s : float
        Pulse length, s (the paper: 1 s, so the plant settles within each pulse).
    ranges_V : sequence of (low, high), one per channel
        Amplitude range of each channel, V; amplitudes are uniform in it.
    seed : int, Generator or None
    accept : callable, optional
        ``accept(amplitudes (k, n_channels)) -> bool (k,)``: pulses it refuses are drawn again
        (for example :meth:`~flexmpc.ident.region.CommandRegion.accepts`, which keeps the
        predicted static forces inside the working space).  The channels are still drawn
        independently; only the pair is refused.

    Returns
    -------
    ndarray, shape (n_samples, n_channels)
        Commands, V.
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise InputError(f"n_samples must be a positive integer, got {n_samples!r}")
    if not (np.isfinite(period_s) and period_s > 0):
        raise InputError(f"period_s must be positive, got {period_s!r}")
    if not (np.isfinite(pulse_s) and pulse_s >= period_s):
        raise InputError(f"pulse_s must be at least period_s = {period_s}, got {pulse_s!r}")
    rngs = np.asarray(ranges_V, dtype=float)
    if rngs.ndim != 2 or rngs.shape[1] != 2 or np.any(rngs[:, 0] > rngs[:, 1]):
        raise InputError(f"ranges_V must be (low, high) pairs with low <= high, got {ranges_V!r}")
    rng = np.random.default_rng(seed)
    per_pulse = max(1, int(round(pulse_s / period_s)))
    n_pulses = -(-n_samples // per_pulse)
    if accept is None:
        amps = rng.uniform(rngs[:, 0], rngs[:, 1], size=(n_pulses, rngs.shape[0]))
    else:
        kept: list[np.ndarray] = []
        n_kept = 0
        for _ in range(MAX_REJECTION_ROUNDS):
            cand = rng.uniform(rngs[:, 0], rngs[:, 1], size=(2 * n_pulses, rngs.shape[0]))
            ok = np.asarray(accept(cand), dtype=bool)
            kept.append(cand[ok])
            n_kept += int(ok.sum())
            if n_kept >= n_pulses:
                break
        else:
            raise InputError(
                f"the region accepts too few pulse amplitudes in {ranges_V!r} "
                f"({n_kept} of {n_pulses} after {MAX_REJECTION_ROUNDS} rounds)"
            )
        amps = np.vstack(kept)[:n_pulses]
    return np.repeat(amps, per_pulse, axis=0)[:n_samples]
