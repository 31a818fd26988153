"""End-to-end identification: pulse-train excitation on a plant (or a user's record), the NARX
fit, and its test metrics."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexmpc.errors import InputError
from flexmpc.ident.chain import (
    check_sensor_filter_s,
    data_dominant_lag,
    data_sensor_filter,
    warn_if_sensor_exceeds_lag,
)
from flexmpc.ident.config import NarxConfig
from flexmpc.ident.dataset import IdentData, check_excitation, collect
from flexmpc.ident.delay import estimate_loop_delay
from flexmpc.ident.evaluation import evaluate_narx, rmse_by_force_band
from flexmpc.ident.excitation import PAPER_RANGES_V, pulse_train
from flexmpc.ident.narx import FitCallback, NarxNet
from flexmpc.ident.progress import lm_progress
from flexmpc.ident.region import (
    DEFAULT_FORCE_RANGE_N,
    DEFAULT_MAX_SPLIT_N,
    CommandRegion,
    find_command_region,
)

_log = logging.getLogger("flexmpc.ident")

__all__ = [
    "IdentResult",
    "identify_on_plant",
    "identify_on_data",
    "excitation_data",
    "data_region",
    "select_lags",
    "default_lags",
    "data_loop_delay",
]


@dataclass(frozen=True)
class IdentResult:
    """Outcome of an identification.

    Attributes
    ----------
    data : IdentData
        The whole record.
    train, test : IdentData
        Its chronological split (the model saw only ``train``).
    model : NarxNet
        The fitted network (its ``metadata_`` holds the data hash, plant parameters, metrics).
    metrics : dict
        Test metrics (:func:`~flexmpc.ident.evaluation.evaluate_narx`) plus ``fit_time_s``,
        ``collect_time_s`` and sample counts.
    """
    data: IdentData
    train: IdentData
    test: IdentData
    model: NarxNet
    metrics: dict[str, Any]


def excitation_data(
    plant: Any,
    *,
    n_samples: int = 50_000,
    seed: int = 0,
    pulse_s: float = 1.0,
    ranges_V: Any = PAPER_RANGES_V,
    region: CommandRegion | None = None,
) -> IdentData:
    """The paper's pulse-train experiment on ``plant`` (Section III-B).

    Parameters
    ----------
    plant : Plant
    n_samples : int
        Samples (paper: 50,000 at 10 ms).
    seed : int
        Seed of the pulse amplitudes and of ``plant.reset``.
    pulse_s : float
        Pulse length, s (paper: 1 s).
    ranges_V : sequence of (low, high)
        Per-channel amplitude ranges, V (paper: [4, 5.5] inner, [0.5, 1.5] outer); ignored
        when ``region`` is given.
    region : CommandRegion, optional
        Excite ``region.box_V``, keeping only pulses that ``region.accepts``; recorded in the
        data's ``source["region"]``.
    """
    accept = None
    if region is not None:
        ranges_V, accept = region.box_V, region.accepts
    u = pulse_train(
        n_samples, period_s=float(plant.control_period_s), pulse_s=pulse_s, ranges_V=ranges_V,
        seed=seed, accept=accept,
    )
    data = collect(plant, u, seed=seed)
    if region is None:
        region = data_region(data, source="explicit_box", box_V=ranges_V)
    data.source["region"] = region.to_dict()
    return data


def data_region(data: IdentData, *, source: str = "data", box_V: Any = None) -> CommandRegion:
    """The region a record covers: its command box (or ``box_V``) and the range and largest
    split of its forces (1st to 99th percentile, so that a few transients do not widen it)."""
    box = (np.column_stack([data.u.min(axis=0), data.u.max(axis=0)]) if box_V is None
           else np.asarray(box_V, dtype=float))
    lo, hi = np.percentile(data.y, [1.0, 99.0])
    split = float(np.percentile(np.abs(data.y[:, 0] - data.y[:, 1]), 99.0))
    return CommandRegion(box, (float(max(lo, 0.0)), float(max(hi, lo + 1e-6))), split,
                         source=source)


def identify_on_data(
    data: IdentData,
    *,
    config: NarxConfig | None = None,
    test_fraction: float = 0.2,
    callback: FitCallback | None = None,
    progress: bool = False,
    sensor_filter_s: float | None = None,
) -> IdentResult:
    """Split ``data`` chronologically, fit a :class:`NarxNet` on the training part, test it.

    Beside the fit it records the chain the record shows (:mod:`flexmpc.ident.chain`): the
    loop delay, the dominant lag per end, and the sensor's filter with its source.

    Parameters
    ----------
    data : IdentData
    config : NarxConfig, optional
        Network and training settings (default: :class:`NarxConfig`'s, with the lag order of
        :func:`default_lags` for the record's loop delay).
    test_fraction : float
        Final fraction kept for testing (paper: 0.2).
    callback : callable, optional
        Passed to :meth:`NarxNet.fit`.
    progress : bool
        Show a progress bar over the LM iterations (on stderr).
    sensor_filter_s : float, optional
        The load-cell conditioner's filter time constant, s, as stated by the user (source
        ``"option"``); without it the twin's own for a twin run, else unknown.

    Returns
    -------
    IdentResult
        The model's metadata holds ``dominant_lag_s``, ``dominant_lag_resolution_s``,
        ``sensor_filter_s`` and ``sensor_filter_source`` for its file (the metrics are
        unchanged).
    """
    if sensor_filter_s is not None:
        check_sensor_filter_s(sensor_filter_s)
    delay = data_loop_delay(data)
    if config is None:  # the default lag order is the loop's (default_lags)
        lags = default_lags(delay["periods"])
        config = NarxConfig(n_y=lags, n_u=lags)
    if not isinstance(config, NarxConfig):
        raise InputError(f"config must be a NarxConfig, got {type(config).__name__}")
    check_excitation(data.u, data.y, config.n_y, config.n_u,
                     name=str(data.source.get("file", "data")))
    check_lags_cover_delay(config.n_u, delay["periods"])
    lag = data_dominant_lag(data, delay["periods"])
    sensor = data_sensor_filter(data, sensor_filter_s)
    warn_if_sensor_exceeds_lag(lag, sensor)
    train, test = data.split(test_fraction)
    if test.n_samples <= config.max_lag + config.horizon_steps:
        raise InputError(
            f"the test split has {test.n_samples} samples; more than "
            f"{config.max_lag + config.horizon_steps} are needed"
        )
    net = NarxNet(config)
    t0 = time.perf_counter()
    if progress:
        with lm_progress(config) as cb:
            net.fit(train.u, train.y, callback=_chain(cb, callback))
    else:
        net.fit(train.u, train.y, callback=callback)
    fit_time_s = time.perf_counter() - t0
    metrics = evaluate_narx(net, test.u, test.y, horizon_steps=config.horizon_steps)
    metrics["one_step_rmse_by_band_N"] = rmse_by_force_band(
        net.predict(test.u, test.y) - test.y[net.max_lag:], test.y[net.max_lag:]
    )
    metrics = {
        "model": "NN",
        "training": config.training,
        "fit_time_s": fit_time_s,
        **metrics,
        "n_train": train.n_samples,
    }
    meta: dict[str, Any] = {
        "training_data_sha256": train.sha256(),
        "data_source": {k: v for k, v in data.source.items() if k != "plant_params"},
        "sample_period_s": data.period_s,
        "metrics": metrics,
        "region": data.source.get("region") or data_region(data).to_dict(),
        "loop_delay_periods": delay["periods"],
        "dominant_lag_s": None if lag is None else lag["lag_s"],
        "dominant_lag_resolution_s": None if lag is None else lag["resolution_s"],
        **sensor,
    }
    metrics["loop_delay"] = delay
    if "plant_params" in data.source:
        meta["plant_params"] = data.source["plant_params"]
    net.metadata_.update(meta)
    return IdentResult(data, train, test, net, metrics)


def data_loop_delay(data: IdentData) -> dict[str, Any]:
    """The loop delay of a record: the one it carries (``source["loop_delay_periods"]``: a
    machine's, measured every period; the twin's own, :func:`~flexmpc.ident.dataset.collect`
    records its ``params.loop_delay_periods``) beside the estimate
    from the data (:func:`~flexmpc.ident.delay.estimate_loop_delay`).

    Returns
    -------
    dict
        ``periods`` (the recorded value where there is one, else the estimate; ``None`` when
        neither is known), ``recorded``, ``estimated``.
    """
    recorded = data.source.get("loop_delay_periods")
    if recorded is not None and (isinstance(recorded, bool) or not isinstance(recorded, int)
                                 or not 1 <= recorded <= 100):
        _log.warning("ignoring the record's loop_delay_periods %r (not an integer from 1 to "
                     "100)", recorded)
        recorded = None
    try:
        estimated: int | None = estimate_loop_delay(data.u, data.y)
    except InputError:
        estimated = None
    periods = int(recorded) if recorded is not None else estimated
    if recorded is not None and estimated is not None and estimated != int(recorded):
        _log.warning("the record says its loop delay is %s period(s), the data show %s",
                     recorded, estimated)
    return {"periods": periods, "recorded": None if recorded is None else int(recorded),
            "estimated": estimated}


#: The lag order without a loop delay to go by (the paper's).
PAPER_LAGS = 2


def default_lags(delay_periods: int | None) -> int:
    """The NARX lag order ``identify`` fits by default: the loop delay plus one (the command
    that acts and one more period of the dynamics), at least the paper's 2; the paper's 2 where
    the delay is not known.

    Measured (docs/identification.md, "The lag order"): on the fast twin (delay 1) lags 2 is
    within two spreads of the best of lags 2-6 on the step, the ramp and the sine in closed loop;
    on the calibrated twin (delay 2) lags 3 is the best there, and lags 2 is 1.5-2.8x worse,
    while its prediction error ranks 3 below 2.
    """
    if delay_periods is None:
        return PAPER_LAGS
    return max(PAPER_LAGS, int(delay_periods) + 1)


def check_lags_cover_delay(n_u: int, delay_periods: int | None) -> None:
    """Refuse input lags shorter than the loop delay (the model would never see the command
    that moves the reading it predicts)."""
    if delay_periods is not None and int(n_u) < int(delay_periods):
        raise InputError(
            f"lags (n_u) {n_u} is shorter than the record's loop delay of {delay_periods} "
            f"period(s): the model would not see the command that acts; use lags >= "
            f"{delay_periods}", param="lags")


def _chain(a: FitCallback | None, b: FitCallback | None) -> FitCallback | None:
    if a is None or b is None:
        return a or b

    def both(*args: Any) -> None:
        a(*args)
        b(*args)

    return both


def identify_on_plant(
    plant: Any,
    *,
    n_samples: int = 50_000,
    seed: int = 0,
    config: NarxConfig | None = None,
    test_fraction: float = 0.2,
    pulse_s: float = 1.0,
    ranges_V: Any = None,
    force_range_N: tuple[float, float] = DEFAULT_FORCE_RANGE_N,
    max_split_N: float = DEFAULT_MAX_SPLIT_N,
    progress: bool = False,
    callback: FitCallback | None = None,
    lag_candidates: Sequence[int] | None = None,
    sensor_filter_s: float | None = None,
) -> IdentResult:
    """Identification on a plant: pulse train, 80/20 split, NARX fit, test metrics.

    By default the pulse train excites the working space ``force_range_N`` with splits up to
    ``max_split_N`` (:func:`~flexmpc.ident.region.find_command_region` finds its command box
    from a short static sweep of ``plant``); ``ranges_V`` excites an explicit box instead
    (the paper's is :data:`~flexmpc.ident.excitation.PAPER_RANGES_V`).

    Parameters
    ----------
    plant : Plant
    n_samples : int
        Samples of the pulse-train experiment (paper: 50,000).
    seed : int
        Seed of the excitation and of ``plant.reset``.
    config : NarxConfig, optional
        Network and training settings.
    test_fraction : float
    pulse_s : float
    ranges_V : sequence of (low, high), optional
        Explicit per-channel pulse amplitudes, V (no sweep).
    force_range_N : (low, high)
        Forces to hold at each end, N (default 6-20).
    max_split_N : float
        Largest difference between the two ends, N (default 4).
    progress : bool
        Show a progress bar over the LM iterations.
    callback : callable, optional
        Passed to :meth:`NarxNet.fit`.
    lag_candidates : sequence of int, optional
        Choose the lag order among these by measurement (:func:`select_lags`; ``metrics``
        then holds ``lag_selection``) instead of ``config``'s.
    sensor_filter_s : float, optional
        The load-cell filter as stated, s (:func:`identify_on_data`); default the twin's own.

    Returns
    -------
    IdentResult

    Examples
    --------
    >>> from flexmpc.plant import FlexurePrinterTwin
    >>> res = identify_on_plant(FlexurePrinterTwin(), n_samples=5000)   # doctest: +SKIP
    >>> res.metrics["one_step_rmse_N"]["mean"]                          # doctest: +SKIP
    """
    t0 = time.perf_counter()
    region = None
    if ranges_V is None:
        region = find_command_region(plant, force_range_N, max_split_N, seed=seed)
    data = excitation_data(plant, n_samples=n_samples, seed=seed, pulse_s=pulse_s,
                           ranges_V=ranges_V if ranges_V is not None else PAPER_RANGES_V,
                           region=region)
    collect_time_s = time.perf_counter() - t0
    if lag_candidates is not None:
        res, _ = select_lags(data, lag_candidates, config=config, test_fraction=test_fraction,
                             progress=progress, sensor_filter_s=sensor_filter_s)
    else:
        res = identify_on_data(
            data, config=config, test_fraction=test_fraction, callback=callback,
            progress=progress, sensor_filter_s=sensor_filter_s
        )
    res.metrics["collect_time_s"] = collect_time_s
    return res




def select_lags(
    data: IdentData,
    candidates: Sequence[int],
    *,
    config: NarxConfig | None = None,
    test_fraction: float = 0.2,
    validation_fraction: float = 0.25,
    progress: bool = False,
    sensor_filter_s: float | None = None,
) -> tuple[IdentResult, dict[str, Any]]:
    """Choose the NARX lag order by measurement, then fit with it.

    For each candidate ``L`` (``n_u = n_y = L``) a network is fitted on the first part of the
    training split and scored on its last ``validation_fraction`` by the
    ``config.horizon_steps``-step prediction RMSE (the error the MPC's prediction horizon
    feels; mean of the two ends); the test split is never seen by the choice.  The chosen
    order is then fitted on the whole training split, as :func:`identify_on_data` does.

    Parameters
    ----------
    data : IdentData
        The identification record.
    candidates : sequence of int
        Lag orders to try, each in [1, 20].
    config : NarxConfig, optional
        Network and training settings; its ``n_u`` and ``n_y`` are replaced.
    test_fraction : float
        Final fraction kept for testing, as :func:`identify_on_data`.
    validation_fraction : float
        Share of the training split that scores the candidates, in (0, 0.5].
    progress : bool
        Progress bars over the fits.
    sensor_filter_s : float, optional
        The load-cell filter as stated, s, for the chosen fit (:func:`identify_on_data`).

    Returns
    -------
    result : IdentResult
        The fit with the chosen order (``metrics["lag_selection"]`` holds the choice).
    selection : dict
        ``candidates``, ``validation_multi_step_rmse_N`` (per candidate, N), ``horizon_steps``,
        ``chosen`` and ``criterion``.

    Raises
    ------
    InputError
        If ``candidates`` is empty or holds an order outside [1, 20], or
        ``validation_fraction`` is outside (0, 0.5].
    """
    config = config or NarxConfig()
    if sensor_filter_s is not None:
        check_sensor_filter_s(sensor_filter_s)
    lags = [int(v) for v in candidates]
    if not lags or any(not 1 <= v <= 20 for v in lags) or len(set(lags)) != len(lags):
        raise InputError(f"candidates must be distinct lag orders in [1, 20], got {list(candidates)!r}",
                         param="candidates")
    delay = data_loop_delay(data)["periods"]
    if delay is not None:
        check_lags_cover_delay(max(lags), delay)
        lags = [v for v in lags if v >= delay]  # shorter input lags cannot see the command
    if not 0.0 < validation_fraction <= 0.5:
        raise InputError(f"validation_fraction must be in (0, 0.5], got {validation_fraction!r}",
                         param="validation_fraction")
    train, _ = data.split(test_fraction)
    scores: dict[int, float] = {}
    for lag in lags:
        cfg = dataclasses.replace(config, n_u=lag, n_y=lag)
        res = identify_on_data(train, config=cfg, test_fraction=validation_fraction,
                               progress=progress)
        scores[lag] = float(res.metrics["multi_step_rmse_N"]["mean"])
    chosen = min(lags, key=lambda v: (scores[v], v))
    selection = {
        "candidates": lags,
        "validation_multi_step_rmse_N": {str(k): v for k, v in scores.items()},
        "horizon_steps": int(config.horizon_steps),
        "chosen": chosen,
        "criterion": (f"smallest {config.horizon_steps}-step prediction RMSE on the last "
                      f"{validation_fraction:.0%} of the training split"),
    }
    result = identify_on_data(data, config=dataclasses.replace(config, n_u=chosen, n_y=chosen),
                              test_fraction=test_fraction, progress=progress,
                              sensor_filter_s=sensor_filter_s)
    result.metrics["lag_selection"] = selection
    result.model.metadata_["metrics"] = result.metrics
    return result, selection
