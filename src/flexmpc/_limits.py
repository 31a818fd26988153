"""The amplifier's command range and the retract command of the printing module, written once.

:class:`~flexmpc.plant.PlantParams` takes its defaults from here, and so do the layers that may
not import the plant: the controllers' default input limits and the supervisor's safe state.
The default working space of an identification (:mod:`flexmpc.ident.region`) is here too, so
that the command line can show it without importing the identification.
"""

from __future__ import annotations

__all__ = ["COMMAND_MIN_V", "COMMAND_MAX_V", "DEFAULT_INPUT_LIMITS_V", "RETRACT_V",
           "DEFAULT_FORCE_RANGE_N", "DEFAULT_MAX_SPLIT_N", "MAX_SENSOR_FILTER_S"]

#: Lowest command of the (inner, outer) amplifier, V.
COMMAND_MIN_V: tuple[float, float] = (0.0, -3.0)
#: Highest command of the (inner, outer) amplifier, V.
COMMAND_MAX_V: tuple[float, float] = (7.0, 4.0)
#: The same as ((inner min, inner max), (outer min, outer max)), V.
DEFAULT_INPUT_LIMITS_V: tuple[tuple[float, float], tuple[float, float]] = tuple(
    zip(COMMAND_MIN_V, COMMAND_MAX_V, strict=True))  # type: ignore[assignment]
#: The command that lifts the print roller off the web (inner, outer), V: on the twin both
#: forces read 0 N.
RETRACT_V: tuple[float, float] = (0.0, -2.0)
#: The forces a user holds by default: 6-20 N at each end (the paper's Fig. 6 spans 8-18 N).
DEFAULT_FORCE_RANGE_N: tuple[float, float] = (6.0, 20.0)
#: The largest difference between the two ends' set points by default, N.
DEFAULT_MAX_SPLIT_N: float = 4.0
#: The longest load-cell conditioning filter time constant a plant or a model file states, s
#: (:class:`~flexmpc.plant.PlantParams` and ``identify --sensor-filter-s``).
MAX_SENSOR_FILTER_S: float = 1.0
