"""The one Table IV runner: every controller on step, ramp and sine, each cell over twin seeds.

A :class:`Table4Plan` says what Table IV runs (its rows, the references and their lengths, the
twin seeds of each reference, the unrecorded settling) and turns the runs' summaries into the
table, each cell recording the reference it ran and the length of its record
(:meth:`Table4Plan.assemble`). ``flexmpc compare`` and ``flexmpc demo`` run a plan here, in this
process (:func:`run_table4`, through :func:`compare_controllers`); ``flexmpc reproduce`` runs
the same plan's runs as tasks of its sweep (:mod:`flexmpc.experiments.table4`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexmpc._paper import TABLE4_REFERENCES
from flexmpc.control.registry import (
    CONTROLLER_SPECS,
    TABLE4_CONTROLLERS,
    controller_spec,
    make_controller,
)
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim.closed_loop import SimResult, simulate_closed_loop
from flexmpc.sim.metrics import summary
from flexmpc.sim.references import Reference, make_reference
from flexmpc.sim.seed_cells import seed_cell

__all__ = ["TABLE4_REFERENCES", "DEFAULT_SETTLE_S", "Table4Row", "Table4Run", "Table4Plan",
           "Comparison", "run_table4", "compare_controllers", "format_table4"]

#: Closed-loop settling on the reference's first value before each record of ``flexmpc
#: compare`` and ``flexmpc demo``, s (the reproduction records from the start: 0).
DEFAULT_SETTLE_S = 1.0


@dataclass(frozen=True)
class Table4Row:
    """One row of Table IV: the controller ``controller`` with ``settings``, named ``label``
    (a registry name, or :data:`~flexmpc.control.specs.MARGIN_ROW`)."""

    label: str
    controller: str
    settings: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class Table4Run:
    """One closed-loop run of a plan: ``row`` on ``reference`` (named ``reference_name``) with
    the twin seed ``seed``, the ``seed_index``-th of the cell; ``key`` names it
    (``table4/<row>/<reference>[/seed<i>]``); ``trace``: keep its trace (Figs. 9-11)."""

    key: str
    row: Table4Row
    reference_name: str
    reference: Reference
    seed_index: int
    seed: int
    trace: bool


def reference_record(name: str, reference: Reference, settle_s: float) -> dict[str, Any]:
    """What a cell records of its reference: ``reference`` (its spec, ``{"kind": ...,
    parameters}``; a profile's ``{"kind": "profile", "source": name}``), ``duration_s`` (the
    length of the record, the reference's natural length, s) and ``settle_s`` (the unrecorded
    settling before it, s)."""
    spec = reference.to_spec() if reference.kind else {"kind": "profile", "source": name}
    return {"reference": spec, "duration_s": float(reference.duration_s),
            "settle_s": float(settle_s)}


@dataclass(frozen=True)
class Table4Plan:
    """What Table IV runs.

    Attributes
    ----------
    rows : tuple of Table4Row
        In the table's order; a row whose controller is not registered is reported
        ``unavailable`` and not run.
    references : mapping of str to Reference
        The references by name, in the table's order.
    seeds : mapping of str to tuple of int
        The twin seeds of each reference's cells (the same for every row, so that rows compare
        seed by seed).
    settle_s : float
        Unrecorded closed-loop settling on the reference's first value before each record, s.
    traced : tuple of str
        Rows whose first seed's run keeps its trace.
    """

    rows: tuple[Table4Row, ...]
    references: Mapping[str, Reference]
    seeds: Mapping[str, tuple[int, ...]]
    settle_s: float = 0.0
    traced: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not self.rows:
            raise InputError("a Table IV plan needs at least one row", param="rows")
        if not self.references:
            raise InputError("a Table IV plan needs at least one reference", param="references")
        for name in self.references:
            if not self.seeds.get(name):
                raise InputError(f"reference {name!r} has no twin seeds; give seeds[{name!r}], "
                                 "one seed or more", param="seeds")
        if not (isinstance(self.settle_s, (int, float)) and np.isfinite(self.settle_s)
                and self.settle_s >= 0):
            raise InputError(f"settle_s must be a non-negative number of seconds, got "
                             f"{self.settle_s!r}", param="settle_s")

    def available(self, row: Table4Row) -> bool:
        """Whether ``row``'s controller is registered."""
        return row.controller in CONTROLLER_SPECS

    @staticmethod
    def key(row: str, reference: str, seed_index: int) -> str:
        """The name of a run: ``table4/<row>/<reference>``, ``/seed<i>`` after the first seed."""
        return f"table4/{row}/{reference}" + (f"/seed{seed_index}" if seed_index else "")

    def runs(self) -> list[Table4Run]:
        """Every run, row by row, reference by reference, seed by seed."""
        return [Table4Run(self.key(row.label, name, i), row, name, ref, i, seed,
                          row.label in self.traced and i == 0)
                for row in self.rows if self.available(row)
                for name, ref in self.references.items()
                for i, seed in enumerate(self.seeds[name])]

    def assemble(self, value: Callable[[Table4Run], dict[str, Any] | None],
                 error: Callable[[Table4Run], str]) -> tuple[dict[str, Any], dict[str, Any]]:
        """The table from the runs' summaries.

        Parameters
        ----------
        value : callable
            ``value(run)``: the run's summary (:func:`flexmpc.sim.metrics.summary`, a
            ``trace`` where it kept one), or ``None`` where it failed.
        error : callable
            ``error(run)``: why a failed run failed.

        Returns
        -------
        table : dict
            ``{row: {reference: cell}}``: the cell over the seeds
            (:func:`flexmpc.sim.seed_cells.seed_cell`) with :func:`reference_record`'s keys; a
            cell with a failed seed ``{"status": "error", "reason": ...}`` naming it; a row of
            an unregistered controller ``{"status": "unavailable", "reason": ...}``.
        traces : dict
            ``{row: {reference: trace}}`` of the traced rows.
        """
        by_cell: dict[tuple[str, str], list[Table4Run]] = {}
        for run in self.runs():
            by_cell.setdefault((run.row.label, run.reference_name), []).append(run)
        table: dict[str, Any] = {}
        traces: dict[str, Any] = {}
        for row in self.rows:
            if not self.available(row):
                table[row.label] = {"status": "unavailable",
                                    "reason": f"controller {row.controller!r} is not registered"}
                continue
            cells: dict[str, Any] = {}
            for name, ref in self.references.items():
                runs = by_cell[(row.label, name)]
                values = [value(run) for run in runs]
                failed = [run for run, v in zip(runs, values, strict=True) if v is None]
                if failed:
                    cells[name] = {"status": "error", "reason": "; ".join(
                        f"{run.key}: {error(run)}" for run in failed)}
                    continue
                trace = values[0].pop("trace", None)  # type: ignore[union-attr]
                if trace is not None:
                    traces.setdefault(row.label, {})[name] = trace
                cells[name] = {**seed_cell(values, list(self.seeds[name])),  # type: ignore[arg-type]
                               **reference_record(name, ref, self.settle_s)}
            table[row.label] = cells
        return table, traces


@dataclass(frozen=True)
class Comparison:
    """Outcome of :func:`run_table4`.

    Attributes
    ----------
    table4 : dict
        ``{row: {reference: {"rmse_N": [inner, outer], "rmse_mean_N": x, "reference": spec,
        "duration_s": s, "settle_s": s, "seeds": [...]}}}``.
    details : dict
        ``{row: {reference: cell}}`` (:meth:`Table4Plan.assemble`: every metric of
        :func:`flexmpc.sim.metrics.summary`, mean over the seeds, with its reference).
    results : dict
        ``{row: {reference: SimResult}}`` of each cell's first seed.
    """

    table4: dict
    details: dict
    results: dict[str, dict[str, SimResult]]

    def to_json(self) -> dict:
        """``{"table4": ..., "details": ...}``."""
        return {"table4": self.table4, "details": self.details}


#: The keys of :attr:`Comparison.table4`'s cells.
TABLE4_KEYS = ("rmse_N", "rmse_mean_N", "reference", "duration_s", "settle_s", "seeds")


def run_table4(
    plan: Table4Plan,
    model: Any,
    *,
    params: PlantParams | None = None,
    on_run: Callable[[Table4Run, dict], None] | None = None,
) -> Comparison:
    """Run every run of ``plan`` in this process, each against a fresh twin of its seed.

    Parameters
    ----------
    plan : Table4Plan
    model : NarxNet
        The identified model the MPCs use (``None`` where every row is a PID).
    params : PlantParams, optional
        The twin (default: nominal).
    on_run : callable, optional
        ``on_run(run, summary)`` after each run (progress reporting).
    """
    params = params or PlantParams()
    summaries: dict[str, dict] = {}
    results: dict[str, dict[str, SimResult]] = {}
    for run in plan.runs():
        twin = FlexurePrinterTwin(params, seed=run.seed)
        ctrl = make_controller(run.row.controller, model=model,
                               config=None if run.row.settings is None else dict(run.row.settings),
                               input_limits_V=twin.input_limits_V,
                               control_period_s=twin.control_period_s)
        res = simulate_closed_loop(twin, ctrl, run.reference, seed=run.seed,
                                   settle_s=plan.settle_s)
        summaries[run.key] = summary(res)
        if run.seed_index == 0:
            results.setdefault(run.row.label, {})[run.reference_name] = res
        if on_run is not None:
            on_run(run, summaries[run.key])
    details, _ = plan.assemble(lambda run: summaries[run.key], lambda run: "not run")
    table4 = {label: {ref: {k: cell[k] for k in TABLE4_KEYS if k in cell}
                      for ref, cell in row.items()}
              for label, row in details.items()}
    return Comparison(table4, details, results)


def compare_controllers(
    model: Any,
    *,
    params: PlantParams | None = None,
    controllers: Sequence[str] = TABLE4_CONTROLLERS,
    references: Sequence[str] = TABLE4_REFERENCES,
    seed: int = 0,
    settle_s: float = DEFAULT_SETTLE_S,
    configs: dict[str, dict] | None = None,
    on_run: Callable[[Table4Run, dict], None] | None = None,
) -> Comparison:
    """Table IV as ``flexmpc compare`` and ``flexmpc demo`` run it: one twin seed for every
    cell, the named references at their default lengths (:func:`make_reference`), settled
    ``settle_s`` first (:func:`run_table4` of that plan).

    Parameters
    ----------
    model : NarxNet
        The identified model the MPCs use.
    params : PlantParams, optional
        The twin (default: nominal).
    controllers, references : sequence of str
        Names (:data:`~flexmpc.control.registry.CONTROLLER_NAMES`, reference names or CSVs).
    seed : int
        Seed of every twin.
    settle_s : float
        See :func:`~flexmpc.sim.simulate_closed_loop`.
    configs : dict, optional
        Per-controller setting overrides.
    on_run : callable, optional
        ``on_run(run, summary)`` after each run (progress reporting).
    """
    for n in controllers:
        controller_spec(n)
    configs = configs or {}
    refs = {name: make_reference(name) for name in references}
    plan = Table4Plan(rows=tuple(Table4Row(n, n, configs.get(n)) for n in controllers),
                      references=refs, seeds={name: (int(seed),) for name in refs},
                      settle_s=settle_s)
    return run_table4(plan, model, params=params, on_run=on_run)


def format_table4(table4: dict) -> str:
    """Table IV as Markdown: mean RMSE of the two ends, N, per controller and reference, and
    the length of each reference's record."""
    first = next(iter(table4.values()), {}) if table4 else {}
    refs = list(first.keys())
    heads = []
    for r in refs:
        d = first[r].get("duration_s") if isinstance(first[r], dict) else None
        heads.append(r if d is None else f"{r} ({d:g} s)")
    lines = ["| controller | " + " | ".join(heads) + " |",
             "|---|" + "---|" * len(refs)]
    for name, row in table4.items():
        vals = []
        for r in refs:
            v = row.get(r, {}).get("rmse_mean_N")
            vals.append("diverged" if v is None or not np.isfinite(v) else f"{v:.4f} N")
        lines.append(f"| {name} | " + " | ".join(vals) + " |")
    return "\n".join(lines)
