"""What each registered controller is (label, colour, family, Table IV membership, exports),
written once and read by every list of controllers: the CLI's help and checks, the Table IV
runner, the export commands, the report's labels and colours.

Plain data without the controllers' code, so that the CLI's help and the report read it without
loading the solvers; :mod:`flexmpc.control.registry` builds the controllers it names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Literal

from flexmpc.errors import InputError

__all__ = [
    "ControllerSpec",
    "CONTROLLER_SPECS",
    "ROW_SPECS",
    "MARGIN_ROW",
    "CONTROLLER_NAMES",
    "MODEL_CONTROLLERS",
    "PID_CONTROLLERS",
    "TABLE4_CONTROLLERS",
    "C_EXPORTABLE",
    "ONNX_EXPORTABLE",
    "controller_spec",
    "row_label",
    "row_colour",
]

Family = Literal["mpc", "pid", "open-loop"]


@dataclass(frozen=True)
class ControllerSpec:
    """What a registered controller is, written once: every list of controllers (the CLI's
    help and checks, Table IV's rows, the export commands, the report's labels and colours)
    is read from :data:`CONTROLLER_SPECS`.

    Attributes
    ----------
    name : str
        The registry name (``--controller NAME``).
    label : str
        Its name in words, as tables and figures print it.
    colour : str
        Its colour in figures, ``#rrggbb``.
    family : {"mpc", "pid", "open-loop"}
        An NN-MPC, a PID (its gains tuned by ``flexmpc tune-pid``, read from a gains
        document), or the open-loop constant command.
    table4 : bool
        Whether it is a row of Table IV (``flexmpc compare``, ``demo``, ``reproduce``).
    exports : frozenset of {"c", "onnx"}
        ``"c"``: ``flexmpc export-c`` writes its step as C; ``"onnx"``: its model is what
        ``flexmpc export-onnx`` writes.
    """

    name: str
    label: str
    colour: str
    family: Family
    table4: bool
    exports: frozenset[str] = frozenset()

    @property
    def needs_model(self) -> bool:
        """Whether it needs an identified model (every NN-MPC)."""
        return self.family == "mpc"

    @property
    def is_pid(self) -> bool:
        """Whether it is one of the PIDs (gains from a ``flexmpc tune-pid`` document)."""
        return self.family == "pid"


_C = frozenset({"c", "onnx"})
_ONNX = frozenset({"onnx"})

#: Every registered controller, in the order of Table IV's rows (``constant`` last, in none).
CONTROLLER_SPECS: Mapping[str, ControllerSpec] = MappingProxyType({s.name: s for s in (
    ControllerSpec("pid", "PID", "#7f7f7f", "pid", True),
    ControllerSpec("pid-ff", "PID + reference feedforward", "#17becf", "pid", True),
    ControllerSpec("pid-2dof", "2-DOF PID + preview feedforward", "#1f77b4", "pid", False),
    ControllerSpec("nnmpc", "NN standard MPC", "#ff7f0e", "mpc", True, _C),
    ControllerSpec("nnmpc-gn", "NN standard MPC (Gauss-Newton)", "#bcbd22", "mpc", True, _C),
    ControllerSpec("robust", "NN robust MPC", "#9467bd", "mpc", True, _ONNX),
    ControllerSpec("adaptive", "NN adaptive MPC", "#2ca02c", "mpc", True, _C),
    ControllerSpec("adaptive-gd", "NN adaptive MPC (gradient descent)", "#98df8a", "mpc", True,
                   _C),
    ControllerSpec("adaptive-paper", "NN adaptive MPC (gain 1)", "#e377c2", "mpc", True, _C),
    ControllerSpec("adaptive-terminal", "NN adaptive MPC + terminal", "#8c564b", "mpc", True,
                   _ONNX),
    ControllerSpec("full-update", "NN MPC, full online update", "#d62728", "mpc", True, _ONNX),
    ControllerSpec("constant", "constant command", "#000000", "open-loop", False),
)})

#: The row of Table IV that runs the shipped ``adaptive`` with its defaults (the delay margin
#: of one period) beside ``adaptive`` on the paper's cost.
MARGIN_ROW = "adaptive-margin"
#: The rows tables and figures name: every controller and :data:`MARGIN_ROW` (a row of
#: ``adaptive``, the name it is built by).
ROW_SPECS: Mapping[str, ControllerSpec] = MappingProxyType({
    **CONTROLLER_SPECS,
    MARGIN_ROW: replace(CONTROLLER_SPECS["adaptive"], name=MARGIN_ROW,
                        label="NN adaptive MPC, delay margin (default)", colour="#006d2c",
                        table4=False),
})

CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLER_SPECS)
#: Controllers that need an identified model.
MODEL_CONTROLLERS: tuple[str, ...] = tuple(n for n, s in CONTROLLER_SPECS.items() if s.needs_model)
#: The PIDs, whose gains a ``flexmpc tune-pid`` document gives.
PID_CONTROLLERS: tuple[str, ...] = tuple(n for n, s in CONTROLLER_SPECS.items() if s.is_pid)
#: The rows of Table IV: gradient descent against Gauss-Newton for the standard (``nnmpc`` /
#: ``nnmpc-gn``) and the adaptive (``adaptive-gd`` / ``adaptive``) NN-MPC, the robust and
#: full-update variants and the two PIDs.
TABLE4_CONTROLLERS: tuple[str, ...] = tuple(n for n, s in CONTROLLER_SPECS.items() if s.table4)
#: The controllers ``flexmpc export-c`` writes as C.
C_EXPORTABLE: tuple[str, ...] = tuple(n for n, s in CONTROLLER_SPECS.items() if "c" in s.exports)
#: The controllers whose model ``flexmpc export-onnx`` writes.
ONNX_EXPORTABLE: tuple[str, ...] = tuple(
    n for n, s in CONTROLLER_SPECS.items() if "onnx" in s.exports)


def controller_spec(name: str) -> ControllerSpec:
    """The spec of the controller called ``name``.

    Raises
    ------
    InputError
        If ``name`` is not registered (the message lists those that are).
    """
    try:
        return CONTROLLER_SPECS[name]
    except (KeyError, TypeError):
        raise InputError(f"controller {name!r} is not one of {', '.join(CONTROLLER_NAMES)}",
                         param="controller") from None


def row_label(name: str) -> str:
    """The label of a controller or row (:data:`ROW_SPECS`) in words; an unknown name as
    itself (a results file written by another version)."""
    spec = ROW_SPECS.get(name)
    return name if spec is None else spec.label


def row_colour(name: str) -> str | None:
    """The colour of a controller or row (:data:`ROW_SPECS`), ``#rrggbb``; ``None`` for an
    unknown name (matplotlib's next colour)."""
    spec = ROW_SPECS.get(name)
    return None if spec is None else spec.colour
