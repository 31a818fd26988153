"""The chain between command and reading that a model file records: the dominant lag the data
show, and the sensor's share of it from a stated source.

The loop delay is :func:`flexmpc.ident.identify.data_loop_delay`'s; the dominant lag is
:func:`~flexmpc.ident.lag.estimate_dominant_lag`'s.  The load cell's conditioning filter (the
sensor's share) is never taken from the data, which cannot split a lag between the plant and
the sensor: it is the conditioner's setting given as ``sensor_filter_s`` (source
``"option"``), else the twin's own ``loadcell_filter_time_constant_s`` for a record the twin
produced (``"twin"``), else unknown (``"unknown"``, value ``None``).
"""

from __future__ import annotations

import logging
from typing import Any

from flexmpc._limits import MAX_SENSOR_FILTER_S
from flexmpc._validate import check_number
from flexmpc.errors import InputError
from flexmpc.ident.dataset import IdentData
from flexmpc.ident.lag import estimate_dominant_lag
from flexmpc.ident.model_io import SENSOR_FILTER_SOURCES

__all__ = ["SENSOR_FILTER_SOURCES", "check_sensor_filter_s", "data_dominant_lag",
           "data_sensor_filter", "describe_chain", "warn_if_sensor_exceeds_lag"]

_log = logging.getLogger("flexmpc.ident")


def check_sensor_filter_s(value: Any, name: str = "sensor_filter_s") -> float:
    """``value`` as the load-cell filter time constant, s: a number in
    [0, :data:`~flexmpc._limits.MAX_SENSOR_FILTER_S`] (0: no filter); else ``InputError``
    naming ``name``."""
    try:
        return check_number(name, value, 0.0, MAX_SENSOR_FILTER_S)
    except InputError as exc:
        raise InputError(str(exc), param=name) from None


def data_sensor_filter(data: IdentData, sensor_filter_s: float | None = None) -> dict[str, Any]:
    """The sensor's filter time constant for a record, and its source.

    Parameters
    ----------
    data : IdentData
    sensor_filter_s : float, optional
        The conditioner's setting, s, as the user states it (wins over the twin's).

    Returns
    -------
    dict
        ``sensor_filter_s`` (float or ``None``) and ``sensor_filter_source`` (one of
        :data:`SENSOR_FILTER_SOURCES`).
    """
    twin_s = _twin_filter_s(data)
    if sensor_filter_s is not None:
        value = check_sensor_filter_s(sensor_filter_s)
        if twin_s is not None and abs(twin_s - value) > 1e-12:
            _log.warning("sensor_filter_s %g s is not the twin's own load-cell filter %g s; "
                         "the stated value is recorded", value, twin_s)
        return {"sensor_filter_s": value, "sensor_filter_source": "option"}
    if twin_s is not None:
        return {"sensor_filter_s": twin_s, "sensor_filter_source": "twin"}
    return {"sensor_filter_s": None, "sensor_filter_source": "unknown"}


def _twin_filter_s(data: IdentData) -> float | None:
    """The twin's own load-cell filter where the record is a twin run's (recorded by
    :func:`~flexmpc.ident.dataset.collect`, never read from a file's claims)."""
    if "file" in data.source:
        return None
    params = data.source.get("plant_params")
    if not isinstance(params, dict):
        return None
    try:
        return check_sensor_filter_s(params.get("loadcell_filter_time_constant_s", 0.0))
    except InputError:
        return None


def data_dominant_lag(data: IdentData, loop_delay_periods: int | None) -> dict[str, Any] | None:
    """The dominant lag of a record (:func:`~flexmpc.ident.lag.estimate_dominant_lag`'s
    ``to_dict``), or ``None`` where the delay is unknown or the record does not show it
    (logged)."""
    if loop_delay_periods is None:
        return None
    try:
        lag = estimate_dominant_lag(data.u, data.y, loop_delay_periods=loop_delay_periods,
                                    period_s=data.period_s)
    except InputError as exc:
        _log.warning("the record does not show its dominant lag: %s", exc)
        return None
    return lag.to_dict()


def warn_if_sensor_exceeds_lag(lag: dict[str, Any] | None, sensor: dict[str, Any]) -> bool:
    """Log (and return ``True``) when the stated sensor filter is longer than the loop's
    dominant lag at either end allows (beyond 20 % plus the resolution): the sensor is a part
    of the loop, so its lag cannot exceed the loop's; the statement or the record is wrong."""
    value = sensor.get("sensor_filter_s")
    if lag is None or value is None:
        return False
    bound = 1.2 * min(lag["lag_s"]) + lag["resolution_s"]
    if value <= bound:
        return False
    _log.warning("the sensor filter %g s (%s) is longer than the loop's dominant lag %s s "
                 "allows: check the statement and the record", value,
                 sensor.get("sensor_filter_source"), [round(v, 4) for v in lag["lag_s"]])
    return True


def describe_chain(meta: dict[str, Any]) -> str:
    """One line on the chain a model file records (its metadata, any version): loop delay,
    dominant lag per end, and the sensor's filter with its source."""
    delay = meta.get("loop_delay_periods")
    parts = [f"loop delay {delay} period(s)" if delay is not None else "loop delay unknown"]
    lag, res = meta.get("dominant_lag_s"), meta.get("dominant_lag_resolution_s")
    if lag is None or res is None:
        parts.append("dominant lag unknown")
    else:
        cells = [f"{name} {v * 1e3:.1f} ms" if v >= res else f"{name} < {res * 1e3:.1f} ms"
                 for name, v in zip(("inner", "outer"), lag, strict=True)]
        parts.append("dominant lag " + ", ".join(cells)
                     + ("" if min(lag) >= res else " (below what the sampling resolves)"))
    source = meta.get("sensor_filter_source", "unknown")
    value = meta.get("sensor_filter_s")
    if source == "unknown" or value is None:
        parts.append("sensor filter unknown (not stated)")
    else:
        why = {"option": "as stated", "twin": "the twin's load-cell filter"}.get(source, source)
        parts.append(f"sensor filter {value * 1e3:.1f} ms ({why})")
    return "; ".join(parts)
