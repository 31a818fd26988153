"""The twins of the experiments: the nominal one with changed parameters, the simulation twin of
the paper, and a recorder of the pressure across the width."""

from __future__ import annotations

from typing import Any

import numpy as np

from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.spec import resolve_plant

__all__ = ["SIMULATION_PLANT", "SIMULATION_SECTIONS", "make_plant", "twin_words",
           "twin_caption", "PressureRecorder"]

#: The twin of the paper's simulations (Tables II-III, Fig. 8): no runout, tension ripple,
#: drift or noise, and no quantisation.
SIMULATION_PLANT: dict[str, Any] = {"disturbances": False, "loadcell_resolution_N": 0.0}
#: The results sections that run on :data:`SIMULATION_PLANT`.
SIMULATION_SECTIONS: tuple[str, ...] = ("table2", "table3", "fig8")


def twin_words(variant: str, *, simulation: bool = False) -> str:
    """The twin of a run in words, as captions and figure labels name it: ``"default twin"``
    or ``"calibrated twin"``; with ``simulation``, its disturbance-free form
    (:data:`SIMULATION_PLANT`)."""
    name = "default" if variant == "fast" else variant
    return f"{name} simulation twin" if simulation else f"{name} twin"


def twin_caption(what: str, variant: str, conditions: str = "", *,
                 simulation: bool = False) -> str:
    """A results section's caption: ``what (conditions, <twin>)``, the twin by
    :func:`twin_words`."""
    words = twin_words(variant, simulation=simulation)
    return f"{what} ({conditions}, {words})" if conditions else f"{what} ({words})"


def make_plant(overrides: dict[str, Any] | None = None, seed: int = 0) -> Any:
    """The twin with ``PlantParams`` keys ``overrides`` changed from the nominal values, or from
    those of the variant named by the key ``variant`` (``flexmpc.plant.PLANT_VARIANTS``;
    :func:`flexmpc.plant.spec.resolve_plant`)."""
    return FlexurePrinterTwin(resolve_plant(overrides or {}), seed=seed)


class PressureRecorder:
    """A ``Plant`` that passes everything to a twin and records its pressure across the width.

    Parameters
    ----------
    twin : FlexurePrinterTwin
    every_steps : int
        Record after every this many periods (and at reset).

    Attributes
    ----------
    time_s : list of float
        Times of the records, s.
    pressure_MPa : list of ndarray, shape (n_strips,)
        Pressure of each strip from the inner to the outer edge, MPa.
    web_mm : list of float
        Printed length at each record (integral of the web speed), mm.
    """
    def __init__(self, twin: Any, every_steps: int) -> None:
        self.twin = twin
        self.every_steps = int(every_steps)
        self.control_period_s = twin.control_period_s
        self.input_names = twin.input_names
        self.output_names = twin.output_names
        self.input_limits_V = twin.input_limits_V
        self._k = 0
        self.time_s: list[float] = []
        self.pressure_MPa: list[np.ndarray] = []

    @property
    def initial_command_V(self) -> np.ndarray:
        return self.twin.initial_command_V

    @property
    def true_contact_force_N(self) -> np.ndarray:
        return self.twin.true_contact_force_N

    def _record(self) -> None:
        self.time_s.append(self._k * self.control_period_s)
        self.pressure_MPa.append(self.twin.pressure_profile_MPa())

    def reset(self, *, seed: int | None = None) -> np.ndarray:
        y = self.twin.reset(seed=seed)
        self._k = 0
        self.time_s, self.pressure_MPa = [], []
        self._record()
        return y

    def step(self, u: np.ndarray) -> np.ndarray:
        y = self.twin.step(u)
        self._k += 1
        if self._k % self.every_steps == 0:
            self._record()
        return y
