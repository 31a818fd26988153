"""The plant layer: the ``Plant`` protocol and the digital twin of the printing module.

Imports nothing from the layers above it (ident, control, sim, ...).
"""

from flexmpc.plant.params import PUBLIC_KEYS, PlantParams, PlantParamsError
from flexmpc.plant.protocol import Plant
from flexmpc.plant.static_gain import DEFAULT_OPERATING_POINT_V, small_signal_gain_N_per_V
from flexmpc.plant.twin import FlexurePrinterTwin, TwinState

__all__ = [
    "FlexurePrinterTwin",
    "Plant",
    "PlantParams",
    "PlantParamsError",
    "PUBLIC_KEYS",
    "TwinState",
    "DEFAULT_OPERATING_POINT_V",
    "small_signal_gain_N_per_V",
]
