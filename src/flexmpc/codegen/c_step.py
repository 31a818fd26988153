"""C99 source of the adaptive NN-MPC step, with one model's weights and sizes fixed in.

Rendered from the template files in ``flexmpc/codegen/templates`` (package data) and the
controller's public :meth:`~flexmpc.control.nnmpc.NNMPC.snapshot`.

The generated step does, in the same order and with the same floating-point operations, what
:meth:`flexmpc.control.nnmpc.NNMPC.step` does with the gradient-descent solver
(:func:`flexmpc.control.kernels.solve_gd`) or the Gauss-Newton one (``solve_gn``; with
``late_weight > 0``, ``solve_gn_two_delays``; with the true-force terms,
``solve_gn_true_force``): scale the
measurement, update the output bias or the input-disturbance estimate from the one-step
prediction error (Algorithm 1 lines 10-12), shift the histories, run ``N`` iterations of the
solver on cost (4), and return the first command in volts.  No heap, no globals written, only ``<math.h>``.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from string import Template

import numpy as np

from flexmpc._io import atomic_open
from flexmpc.control.nnmpc import LIMIT_TOLERANCE, NNMPC, NNMPCSnapshot
from flexmpc.control.problem import (
    ARMIJO_MAX_BACKTRACKS,
    ARMIJO_SUFFICIENT_DECREASE,
    GN_INITIAL_DAMPING,
)
from flexmpc.control.specs import C_EXPORTABLE
from flexmpc.errors import InputError

__all__ = ["CSource", "generate_c", "write_c", "check_exportable", "state_fields", "state_bytes",
           "PREFIX"]

#: Prefix of every exported C name (functions, type, macros in upper case).
PREFIX = "flexmpc"


@dataclass(frozen=True)
class CSource:
    """Generated files of one controller.

    Attributes
    ----------
    header : str
        ``flexmpc_step.h``: sizes, the state type and the API.
    source : str
        ``flexmpc_step.c``: the constants and the step.
    readme : str
        ``README.md`` of the export directory.
    """

    header: str
    source: str
    readme: str

    HEADER_NAME = "flexmpc_step.h"
    SOURCE_NAME = "flexmpc_step.c"
    README_NAME = "README.md"


def check_exportable(controller: NNMPC) -> None:
    """Refuse a controller whose variant the C step does not implement.

    Parameters
    ----------
    controller : NNMPC

    Raises
    ------
    InputError
        For the terminal-constraint, robust (min-max) and full-online-update variants, which
        the export does not cover.
    """
    if not isinstance(controller, NNMPC):
        raise InputError(
            f"controller must be an NNMPC, got {type(controller).__name__}"
        )
    c = controller.config
    unsupported = []
    if c.terminal:
        unsupported.append("terminal=True")
    if c.robust_bias_N > 0:
        unsupported.append("robust_bias_N > 0")
    if c.online_rate > 0:
        unsupported.append("online_rate > 0")
    if unsupported:
        raise InputError(
            "the C export covers the NN-MPC with output-bias or input-disturbance adaptation "
            f"and the gradient-descent or Gauss-Newton solver ({', '.join(C_EXPORTABLE)}); not "
            + ", ".join(unsupported)
        )


def _num(v: float) -> str:
    """A C double literal that reads back as exactly ``v``."""
    v = float(v)
    if not np.isfinite(v):
        raise InputError(f"cannot export the non-finite constant {v!r}")
    text = repr(v)
    if "e" not in text and "." not in text and "inf" not in text:
        text += ".0"
    return text


def _vec(a: np.ndarray) -> str:
    return "{" + ", ".join(_num(v) for v in np.asarray(a, dtype=float).ravel()) + "}"


def _mat(a: np.ndarray, indent: str = "    ") -> str:
    a = np.asarray(a, dtype=float)
    rows = [indent + _vec(row) for row in a]
    return "{\n" + ",\n".join(rows) + "\n}"


#: Where the templates live (package data): ``flexmpc_step.h.in``, ``flexmpc_step.c.in``,
#: ``README.md.in``, rendered by :class:`string.Template` (``${NAME}`` fields) after their
#: conditional lines are resolved (:func:`_select`).
TEMPLATE_DIR = "templates"


@dataclass(frozen=True)
class StateField:
    """One member of the C ``flexmpc_state``: type, name, dimensions (C text and value)."""

    ctype: str
    name: str
    dims: tuple[tuple[str, int], ...] = ()
    comment: str = ""
    section: str = ""

    @property
    def count(self) -> int:
        """Elements."""
        return int(np.prod([v for _, v in self.dims])) if self.dims else 1


def state_fields(snapshot: NNMPCSnapshot) -> list[StateField]:
    """The members of ``flexmpc_state`` for ``snapshot``, in order: the one list the header and
    :func:`state_bytes` are made from."""
    w, c = snapshot.weights, snapshot.config
    ny, nu, hn, nin = ("FLEXMPC_NY", w.n_y), ("FLEXMPC_NU", w.n_u), ("FLEXMPC_HIDDEN", w.hidden), \
        ("FLEXMPC_NIN", w.w1.shape[1])
    p, m = ("FLEXMPC_P", c.prediction_horizon_steps), ("FLEXMPC_M", c.control_horizon_steps)
    two = ("2", 2)
    nc = ("2 * FLEXMPC_M", 2 * c.control_horizon_steps)
    f = StateField
    out = [
        f("double", "y_hist", (ny, two), "y(k), y(k-1), ...", "controller state (scaled units)"),
        f("double", "u_hist", (nu, two), "u(k-1), u(k-2), ..."),
        f("double", "u_fix", (two,), "command decided one period ahead (delay 1)"),
        f("double", "u_prev", (two,), "command before the plan"),
        f("double", "U", (m, two), "the plan"),
        f("double", "b2", (two,), "output-layer bias in use"),
        f("double", "dist_u", (two,), "input-disturbance estimate"),
        f("double", "d_last", (two,)),
        f("double", "pred", (two,), "one-step prediction of the next y"),
        f("double", "at_limit", (two,), "1 where the last command sat at its limit"),
        f("int", "have_pred"),
        f("double", "cost", (), "cost (4) reached", "diagnostics of the last step"),
        f("int", "iterations"),
        f("int", "status"),
        f("double", "x", (p, nin), "", "workspace"),
        f("double", "hid", (p, hn)),
        f("double", "dlt", (p, hn)),
        f("double", "gy", (p, two)),
        f("double", "ypred", (p, two)),
        f("double", "grad", (m, two)),
        f("double", "target", (p, two)),
        f("double", "uh_eff", (nu, two)),
        f("double", "uf_eff", (two,)),
        f("double", "up_eff", (two,)),
        f("double", "lo_eff", (two,)),
        f("double", "hi_eff", (two,)),
    ]
    if c.solver != "gn" and c.line_search:
        out.append(f("double", "trial", (m, two), "", "line-search workspace"))
    if c.solver == "gn":
        out += [
            f("double", "sens", (p, two, nc), "", "Levenberg-Marquardt workspace"),
            f("double", "dx", (nin, nc)),
            f("double", "a", (hn, nc)),
            f("double", "jtj", (nc, nc)),
            f("double", "jtj_d", (nc, nc)),
            f("double", "jtr", (nc,)),
            f("double", "step", (nc,)),
            f("double", "trial", (m, two)),
        ]
        if snapshot.problem.true_force_on:
            out += [
                f("double", "force", (p, two), "", "true-force workspace"),
                f("double", "os_sign", (p, two)),
                f("double", "os_eps", (p, two)),
                f("double", "dforce", (nc,)),
            ]
    return out


def _render_fields(fields_: list[StateField]) -> str:
    lines = []
    for fld in fields_:
        if fld.section:
            lines.append(f"    /* {fld.section} */")
        decl = f"    {fld.ctype} {fld.name}" + "".join(f"[{t}]" for t, _ in fld.dims) + ";"
        if fld.comment:
            decl = f"{decl:<36}/* {fld.comment} */"
        lines.append(decl)
    return "\n".join(lines)


def state_bytes(snapshot: NNMPCSnapshot) -> int:
    """``sizeof(flexmpc_state)`` on a target with 8-byte doubles and 4-byte ints aligned to
    their size (x86-64, AArch64), computed from :func:`state_fields` (numpy's aligned struct
    layout is C's)."""
    spec = [(fld.name, "f8" if fld.ctype == "double" else "i4",
             tuple(v for _, v in fld.dims)) for fld in state_fields(snapshot)]
    return int(np.dtype(spec, align=True).itemsize)


def _template_text(name: str) -> str:
    return resources.files("flexmpc.codegen").joinpath(TEMPLATE_DIR, name).read_text(
        encoding="utf-8")


def _select(text: str, flags: dict[str, bool], name: str = "template") -> str:
    """``text`` with its conditional lines resolved: a line ``@if FLAG`` (from the first
    column) opens a block kept where ``flags[FLAG]`` is true, ``@else`` switches to the
    opposite, ``@endif`` closes it (blocks nest); the marker lines themselves are dropped, so
    a variant without the flag renders exactly as the template did before the block."""
    out: list[str] = []
    stack: list[tuple[bool, bool]] = []  # (this block's condition, the enclosing one kept)
    keep = True
    for number, line in enumerate(text.splitlines(keepends=True), 1):
        words = line.split()
        if line.startswith("@if") and len(words) == 2 and words[0] == "@if":
            if words[1] not in flags:
                raise RuntimeError(f"{name}:{number}: unknown condition {words[1]!r}")
            stack.append((bool(flags[words[1]]), keep))
            keep = keep and bool(flags[words[1]])
        elif line.startswith("@else") and words == ["@else"]:
            if not stack:
                raise RuntimeError(f"{name}:{number}: @else outside @if")
            cond, outer = stack[-1]
            stack[-1] = (not cond, outer)
            keep = outer and not cond
        elif line.startswith("@endif") and words == ["@endif"]:
            if not stack:
                raise RuntimeError(f"{name}:{number}: @endif outside @if")
            keep = stack.pop()[1]
        elif line.startswith("@"):
            raise RuntimeError(f"{name}:{number}: malformed condition line {line.strip()!r}")
        elif keep:
            out.append(line)
    if stack:
        raise RuntimeError(f"{name}: {len(stack)} @if without @endif")
    return "".join(out)


def _render(name: str, values: dict[str, str], flags: dict[str, bool]) -> str:
    text = _select(_template_text(name), flags, name)
    try:
        return Template(text).substitute(values)
    except (KeyError, ValueError) as exc:  # a field the renderer does not fill: a defect
        raise RuntimeError(f"template {name}: unfilled or malformed field {exc}") from None


def generate_c(controller: NNMPC, *, model_name: str = "a flexmpc model") -> CSource:
    """C99 source of ``controller``'s step.

    Parameters
    ----------
    controller : NNMPC
        An NN-MPC without terminal constraint, robust or online variants (``adaptive``, by
        default solved by Gauss-Newton, ``adaptive-gd``, ``adaptive-paper``, ``nnmpc``,
        ``nnmpc-gn``); its
        weights, scaling, step size ``eta``, horizons, limits and adaptation settings are fixed
        into the source.
    model_name : str
        Named in the files' comments.

    Returns
    -------
    CSource

    Raises
    ------
    InputError
        For a variant the export does not implement (:func:`check_exportable`).
    """
    check_exportable(controller)
    snap = controller.snapshot()
    c, w = snap.config, snap.weights
    lo, hi = snap.u_lo_s, snap.u_hi_s
    lim = np.asarray(c.input_limits_V, dtype=float)
    gain_inv = np.asarray(snap.gain_inv, dtype=float)
    gn = c.solver == "gn"
    late = gn and c.late_weight > 0
    solver_text = ("Levenberg-Marquardt (Gauss-Newton)" if gn else
                   "line-search gradient-descent" if c.line_search else "gradient-descent")
    variant = (f"{solver_text} NN-MPC, {c.disturbance_model} disturbance model, bias gain "
               f"{c.bias_gain:g}, delay {c.delay_steps}, "
               f"{'warm' if c.warm_start else 'cold'} start")
    if late:
        variant += f", late-scenario weight {c.late_weight:g}"
    true_force = gn and snap.problem.true_force_on
    tf_a, tf_w, os_w, os_share, os_band, os_floor = snap.problem.true_force_args()
    if true_force:
        variant += (f", true force behind a {controller.sensor_filter_s:g} s sensor filter "
                    f"(weight {tf_w:g}, overshoot bound weight {os_w:g})")
    name = model_name.replace("*/", "* /").replace("@", "(at)")
    values = {
        "MODEL": name,
        "VARIANT": variant,
        "NY": str(w.n_y),
        "NU": str(w.n_u),
        "HIDDEN": str(w.hidden),
        "NIN": str(w.w1.shape[1]),
        "P": str(c.prediction_horizon_steps),
        "M": str(c.control_horizon_steps),
        "N": str(c.iterations),
        "W1": _mat(w.w1),
        "B1": _vec(w.b1),
        "W2": _mat(w.w2),
        "B2": _vec(w.b2),
        "U_MIN": _vec(w.u_min_V),
        "U_GAIN": _vec(w.u_gain),
        "Y_MIN": _vec(w.y_min_N),
        "Y_GAIN": _vec(w.y_gain),
        "U_LO": _vec(lo),
        "U_HI": _vec(hi),
        "GAIN_INV": _mat(gain_inv),
        "OFFSET_TO_BIAS": _mat(np.asarray(snap.offset_to_bias, dtype=float)),
        "BIAS_TO_OFFSET": _mat(np.linalg.inv(np.asarray(snap.offset_to_bias, dtype=float))),
        "Y0": _vec(np.zeros(2)),
        "U0": _vec(np.zeros(2)),
        "ETA": _num(snap.eta),
        "LAM": _num(c.move_weight),
        "LATE_WEIGHT": _num(c.late_weight),
        "TOL": _num(c.tolerance),
        "BIAS_GAIN": _num(c.bias_gain),
        "INPUT_MODEL": "1" if c.disturbance_model == "input" else "0",
        "N_FIX": str(c.delay_steps),
        "WARM": "1" if c.warm_start else "0",
        "SOLVER_GN": "1" if gn else "0",
        "SOLVER_TEXT": solver_text,
        "STATE_FIELDS": _render_fields(state_fields(snap)),
        "STATE": str(state_bytes(snap)),
        "MU0": _num(GN_INITIAL_DAMPING),
        "EXTEND": "1" if snap.problem.model_box_edge is not None else "0",
        "EDGE": _num(snap.problem.model_box_edge if snap.problem.model_box_edge is not None
                     else 1.0),
        "LIMIT_TOL": _num(LIMIT_TOLERANCE),
        "LINE_SEARCH": "1" if (c.line_search and not gn) else "0",
        "MAX_BACKTRACKS": str(ARMIJO_MAX_BACKTRACKS),
        "ARMIJO_SIGMA": _num(ARMIJO_SUFFICIENT_DECREASE),
        "LO0": f"{lim[0, 0]:g}", "HI0": f"{lim[0, 1]:g}",
        "LO1": f"{lim[1, 0]:g}", "HI1": f"{lim[1, 1]:g}",
        "TF_A": _num(tf_a), "TF_WEIGHT": _num(tf_w), "OS_WEIGHT": _num(os_w),
        "OS_SHARE": _num(os_share), "OS_BAND": _vec(os_band), "OS_FLOOR": _vec(os_floor),
    }
    # the late scenario (solve_gn_two_delays) and the true force (solve_gn_true_force):
    # template blocks only their variants render
    flags = {"LATE": late, "TRUE_FORCE": true_force}
    return CSource(header=_render("flexmpc_step.h.in", values, flags),
                   source=_render("flexmpc_step.c.in", values, flags),
                   readme=_render("README.md.in", values, flags))


def write_c(controller: NNMPC, out_dir: str | Path, *, model_name: str = "a flexmpc model"
            ) -> list[Path]:
    """Write ``flexmpc_step.h``, ``flexmpc_step.c`` and ``README.md`` into ``out_dir``.

    Each file is written atomically; the directory is created if missing.

    Parameters
    ----------
    controller : NNMPC
    out_dir : str or Path
    model_name : str

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"out_dir {str(out)!r} exists and is not a directory", param="out_dir")
    src = generate_c(controller, model_name=model_name)
    paths = []
    for fname, text in ((CSource.HEADER_NAME, src.header), (CSource.SOURCE_NAME, src.source),
                        (CSource.README_NAME, src.readme)):
        path = out / fname
        with atomic_open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        paths.append(path)
    return paths
