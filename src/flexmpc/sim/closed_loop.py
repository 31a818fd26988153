"""Closed-loop simulation of a plant and a controller, and its result record."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexmpc.control.protocol import Controller, ControllerInfo
from flexmpc.errors import InputError
from flexmpc.narx import check_sample_period
from flexmpc.plant.protocol import Plant
from flexmpc.report.figures import save_figure
from flexmpc.report.tracking import draw_tracking
from flexmpc.sim.references import BUILTIN_REFERENCES, Reference

__all__ = ["SimResult", "simulate_closed_loop", "TRACE_COLUMNS"]

#: Columns of a trace / dataset file (DESIGN.md "Files"), in order.
TRACE_COLUMNS = ("time_s", "u_inner_V", "u_outer_V", "force_inner_N", "force_outer_N")

#: Periods whose reference previews are sampled in one call.
_PREVIEW_BLOCK = 1024
#: References whose ``values_N`` is elementwise in time (and ``preview`` the base class's).


@dataclass(frozen=True)
class SimResult:
    """A closed-loop run, in the manner of python-control's ``TimeResponseData``.

    Sample ``k`` holds the measurement ``y[k]`` taken at ``time_s[k]``, the command ``u[k]``
    computed from it and applied over ``[k, k+1)``, and the reference ``r[k]`` it should match.

    Attributes
    ----------
    time_s : ndarray, shape (n,)
    y_N : ndarray, shape (n, 2)
        Measured forces (inner, outer), N.
    u_V : ndarray, shape (n, 2)
        Commands, V.
    reference_N : ndarray, shape (n, 2)
    true_force_N : ndarray, shape (n, 2), or None
        The twin's true contact force (no wrap load, noise or quantisation), where known.
    info : tuple of ControllerInfo, length n
    controller_name : str
    """
    time_s: np.ndarray
    y_N: np.ndarray
    u_V: np.ndarray
    reference_N: np.ndarray
    true_force_N: np.ndarray | None
    info: tuple[ControllerInfo, ...]
    controller_name: str = ""

    @property
    def solve_time_s(self) -> np.ndarray:
        """Per-step controller time, s, shape (n,)."""
        return np.array([i.solve_time_s for i in self.info])

    @property
    def status(self) -> list[str]:
        """Per-step controller status."""
        return [i.status for i in self.info]

    def to_frame(self):
        """The run as a pandas DataFrame, one row per period, units in the column names.

        Columns: ``time_s``; ``u_inner_V``, ``u_outer_V`` (commands); ``force_inner_N``,
        ``force_outer_N`` (measured); ``ref_inner_N``, ``ref_outer_N``; where known
        ``true_force_inner_N``, ``true_force_outer_N`` (contact force without noise);
        ``solve_time_us`` (controller step time); ``cost`` (the controller's cost, scaled units,
        dimensionless) and ``status``.  The first five are the trace columns of the dataset and
        run-log files (:data:`TRACE_COLUMNS`).

        Returns
        -------
        pandas.DataFrame
        """
        # lazy: pandas is slow to import; only tables and files need it
        import pandas as pd

        data = {
            "time_s": self.time_s,
            "u_inner_V": self.u_V[:, 0],
            "u_outer_V": self.u_V[:, 1],
            "force_inner_N": self.y_N[:, 0],
            "force_outer_N": self.y_N[:, 1],
            "ref_inner_N": self.reference_N[:, 0],
            "ref_outer_N": self.reference_N[:, 1],
        }
        if self.true_force_N is not None:
            data["true_force_inner_N"] = self.true_force_N[:, 0]
            data["true_force_outer_N"] = self.true_force_N[:, 1]
        data["solve_time_us"] = self.solve_time_s * 1e6
        data["cost"] = np.array([i.cost for i in self.info])
        data["status"] = self.status
        return pd.DataFrame(data)

    def to_pandas(self):
        """The same as :meth:`to_frame` (the name pandas-minded libraries use)."""
        return self.to_frame()

    def plot(self, path: str | Path | None = None, *, title: str | None = None):
        """The standard tracking figure of this run: forces against the reference, the tracking
        error, commands.

        Drawn by :func:`flexmpc.report.tracking.draw_tracking`, the figure of ``flexmpc demo``,
        ``flexmpc compare`` and ``flexmpc simulate --figure``: per end the forces (dashed, the
        true contact force where known), under them the tracking error (reference minus
        measured force, N, on an axis sharing the time axis) and the commands.

        Parameters
        ----------
        path : path ending in ``.png``, optional
            Write the figure there (atomically) and close it.
        title : str, optional
            Default: the controller's name.

        Returns
        -------
        Path or matplotlib.figure.Figure
            ``path`` if given, else the open figure (e.g. to show in a notebook).
        """
        if path is not None and Path(path).suffix.lower() != ".png":
            raise InputError(f"figure path {str(path)!r} must end in .png")
        name = self.controller_name or "run"
        fig = draw_tracking(
            {name: {"": self}}, controllers=(name,), references=("",),
            true_force_of=(name,), show_commands=True,
            title=title if title is not None else f"Closed loop on the twin: {name}",
        )
        return fig if path is None else save_figure(fig, path)


def simulate_closed_loop(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    duration_s: float | None = None,
    *,
    seed: int | None = None,
    history: int = 4,
    progress: bool = False,
    settle_s: float = 0.0,
) -> SimResult:
    """Run ``controller`` against ``plant`` following ``reference``.

    The loop, each period ``k``: read ``y(k)``; ``u(k) = controller.step(y(k), r(k+1..k+P))``;
    ``y(k+1) = plant.step(u(k))``.  The controller is reset with ``history`` copies of the first
    measurement and of the plant's initial command (the plant starts at that command's static
    equilibrium).

    Parameters
    ----------
    plant : Plant
    controller : Controller
    reference : Reference
    duration_s : float, optional
        Simulated time, s (default: the reference's length).
    seed : int, optional
        Passed to ``plant.reset``.
    history : int
        Rows of past data given to ``controller.reset``.
    progress : bool
        Show a progress bar.
    settle_s : float
        Before the record starts, run the closed loop this long on the reference's initial value
        (the machine brought into contact at the set point before printing), unrecorded; 0 (the
        default) starts the record at the plant's initial equilibrium.

    Returns
    -------
    SimResult
    """
    dt = float(plant.control_period_s)
    check_sample_period(getattr(controller, "sample_period_s", None), dt)
    duration = reference.duration_s if duration_s is None else float(duration_s)
    if not np.isfinite(duration) or duration <= 0:
        raise InputError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
    if not (np.isfinite(settle_s) and settle_s >= 0):
        raise InputError(f"settle_s must be a non-negative number of seconds, got {settle_s!r}")
    n = int(round(duration / dt))
    y = np.asarray(plant.reset(seed=seed), dtype=float)
    u0 = np.asarray(getattr(plant, "initial_command_V", np.mean(plant.input_limits_V, axis=1)))
    controller.reset(np.tile(y, (history, 1)), np.tile(u0, (history, 1)))
    preview = max(1, int(getattr(controller, "preview_steps", 1)))
    if settle_s > 0:
        r_hold = np.tile(reference.values_N(np.zeros(1))[0], (preview, 1))
        for _ in range(int(round(settle_s / dt))):
            y = np.asarray(plant.step(np.asarray(controller.step(y, r_hold), dtype=float)))
    t = np.arange(n) * dt
    ys = np.empty((n, 2))
    us = np.empty((n, 2))
    refs = reference.values_N(t)
    has_true = hasattr(plant, "true_contact_force_N")
    true = np.empty((n, 2)) if has_true else None
    infos: list[ControllerInfo] = []
    bar = None
    if progress:
        # lazy: rich only for progress display, which is optional
        from rich.progress import Progress

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("closed loop", total=n)
    # the built-in references' previews r(k+1..k+P) for a block of periods at once: the same
    # times as ``reference.preview(t[k], preview, dt)`` (t[k] + dt j, the same operations) and,
    # their values_N being elementwise in time, the same values
    batched = type(reference) in BUILTIN_REFERENCES
    offsets = dt * np.arange(1, preview + 1)
    block = _PREVIEW_BLOCK
    previews = None
    step, clock = controller.step, time.perf_counter
    try:
        for k in range(n):
            ys[k] = y
            if has_true:
                true[k] = plant.true_contact_force_N
            if batched:
                j = k % block
                if j == 0:
                    tb = t[k:k + block, None] + offsets
                    previews = reference.values_N(tb.ravel()).reshape(tb.shape[0], preview, 2)
                r_future = previews[j]
            else:
                r_future = reference.preview(t[k], preview, dt)
            t0 = clock()
            u = np.asarray(step(y, r_future), dtype=float)
            elapsed = clock() - t0
            info = controller.last_info
            if info.solve_time_s == 0.0:
                info = ControllerInfo(
                    cost=info.cost, iterations=info.iterations, prediction_N=info.prediction_N,
                    output_bias=info.output_bias, solve_time_s=elapsed, status=info.status,
                    extra=info.extra,
                )
            infos.append(info)
            us[k] = u
            y = np.asarray(plant.step(u), dtype=float)
            if bar is not None and k % 200 == 0:
                bar.update(task, completed=k)
    finally:
        if bar is not None:
            bar.stop()
    return SimResult(
        time_s=t, y_N=ys, u_V=us, reference_N=refs, true_force_N=true, info=tuple(infos),
        controller_name=getattr(controller, "name", type(controller).__name__),
    )
