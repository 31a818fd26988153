"""``flexmpc reproduce``: every table and figure of the paper on the twin, and the report."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import PlantNameOpt, SeedOpt
from flexmpc.cli._times import time_help
from flexmpc.errors import InputError

HELP = (
    "Reproduce the paper's Tables I-VII and Figs. 7-13 (and a Monte Carlo beyond it) on the "
    "twin; writes results.json, report.md, a self-contained report.html and the PNGs to --out."
    "\n\nSweeps run on dask.distributed: a local cluster of --workers processes on 127.0.0.1 by "
    "default, an existing cluster with --scheduler, or serially in this process with --workers "
    "1. Every task has a fixed seed, so the results do not depend on how they were run."
    "\n\n"
    + time_help("reproduce")
    + """

Examples:

  flexmpc reproduce --quick --out repro_quick

  flexmpc reproduce --workers 2 --out repro_full

  flexmpc reproduce --scheduler tcp://10.0.0.5:8786 --out repro_full

  flexmpc reproduce --from-results repro_full/results.json --out repro_full

  flexmpc reproduce --quick --pid-gains gains.json --out repro_quick

  flexmpc reproduce --plant calibrated --workers 2 --out repro_calibrated
"""
)


def _default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def register(app: typer.Typer) -> None:
    @app.command("reproduce", help=HELP)
    def reproduce(
        out: Annotated[Path, typer.Option(help="output directory (created if missing)")],
        quick: Annotated[bool, typer.Option(help="short runs, coarse grids, few draws")] = False,
        workers: Annotated[
            int, typer.Option(help="worker processes of the local cluster; 1: serial")
        ] = _default_workers(),
        scheduler: Annotated[
            str | None, typer.Option(help="address of an existing dask scheduler")
        ] = None,
        seed: SeedOpt = 0,
        from_results: Annotated[
            Path | None,
            typer.Option(help="only write the report from an existing results.json"),
        ] = None,
        force: Annotated[
            bool, typer.Option(help="write into an existing directory flexmpc did not make")
        ] = False,
        pid_gains: Annotated[
            Path | None,
            typer.Option(help="gains of pid / pid-ff from flexmpc tune-pid, JSON, or fast / "
                              "calibrated for the shipped ones (default: the --plant's)"),
        ] = None,
        plant: PlantNameOpt = "fast",  # the twin every experiment runs on
        lags: Annotated[
            str, typer.Option(help="NARX lag orders of the controllers' model: 'auto' chooses "
                                   "among 2,3,4 by measurement; N or a list 'N,M' to choose from")
        ] = "auto",
    ) -> None:
        from flexmpc import _io
        from flexmpc._io import check_path, prepare_output_dir, write_json
        from flexmpc.cli._common import check_input_file
        from flexmpc.report.writer import load_results, write_report

        check_path(out, "--out")
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {str(out)!r} exists and is not a directory")
        if not 1 <= workers <= 256:
            raise InputError(f"--workers must be in [1, 256], got {workers}")
        if seed < 0:
            raise InputError(f"--seed must be non-negative, got {seed}")
        if from_results is not None:
            check_input_file(from_results, "--from-results", _io.MAX_RESULTS_BYTES)
            results = load_results(from_results)
            prepare_output_dir(out, "--out", force=force)
            paths = write_report(results, out)
            typer.echo(f"report: {paths['report.html']} ({len(paths) - 2} figures)")
            return
        from flexmpc.experiments.config import full_config, quick_config
        from flexmpc.plant.params import PLANT_VARIANTS
        from flexmpc.plant.spec import plant_name, resolve_plant
        from flexmpc.tuning.pid_tuner import gains_for_loop_delay, gains_for_plant, load_gains

        params = resolve_plant(plant, option="--plant")
        variant = plant if plant in PLANT_VARIANTS else None
        lag_orders = _parse_lags(lags)
        gains = None
        # a variant's own shipped gains; for a file, those tuned for its loop delay
        gains_source = pid_gains if pid_gains is not None else (
            gains_for_plant(variant) if variant is not None
            else gains_for_loop_delay(params.loop_delay_periods))
        if gains_source is not None:
            gains = load_gains(gains_source)
        config = (quick_config if quick else full_config)(
            seed=seed, pid_gains=gains, plant_variant=variant or plant_name(plant),
            plant_params=None if variant is not None else params.to_dict(),
            ident_lags=lag_orders)
        prepare_output_dir(out, "--out", force=force)
        results = _run_with_progress(config, workers, scheduler)
        write_json(out / "results.json", results)
        paths = write_report(results, out)
        meta = results["meta"]
        typer.echo(
            f"{config.name} reproduction: {meta['n_tasks']} tasks in "
            f"{meta['times_s']['total_s']:.1f} s on {meta['runner']['mode']} "
            f"({meta['runner']['workers']} worker(s)) -> {out / 'results.json'}, "
            f"{paths['report.html']}"
        )
        t4 = results.get("table4")
        if isinstance(t4, dict) and t4.get("n_seeds"):
            v = t4.get("phenomenon") or {}
            words = {True: "appears", False: "does not appear"}.get(v.get("appears"),
                                                                    "not judged")
            typer.echo(f"Table IV: {t4['n_seeds']} paired twin seeds per cell (full: "
                       f"{full_config().table4_seeds}); the paper's phenomenon {words}"
                       + (f": {v['missing']}" if v.get("missing") else ""))
        failed = meta["failed_tasks"]
        if failed:
            for key, err in list(failed.items())[:10]:
                typer.echo(f"failed: {key}: {err.splitlines()[0]}", err=True)
            typer.echo(f"flexmpc: {len(failed)} task(s) failed (see results.json meta)", err=True)
            raise SystemExit(1)


def _parse_lags(text: str) -> tuple[int, ...]:
    """``--lags``: ``auto`` (2, 3, 4), one order, or a comma-separated list of orders in
    [1, 20]."""
    if text.strip() == "auto":
        return (2, 3, 4)
    try:
        orders = sorted({int(v) for v in text.split(",")})
    except ValueError:
        orders = []
    if not orders or any(not 1 <= v <= 20 for v in orders):
        raise InputError(f"--lags must be 'auto', an order or a list of orders in [1, 20] "
                         f"such as 2,3,4, got {text!r}")
    return tuple(orders)


def _run_with_progress(config, workers: int, scheduler: str | None) -> dict:
    """Run the reproduction with one rich progress bar per phase (on stderr)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from flexmpc.experiments.reproduce import run_reproduction

    console = Console(stderr=True)
    bars: dict[str, int] = {}
    with Progress(
        TextColumn("{task.description:<15}"), BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), TimeRemainingColumn(), console=console,
    ) as progress:

        def on_progress(label: str, done: int, total: int) -> None:
            if label not in bars:
                bars[label] = progress.add_task(label, total=total)
            progress.update(bars[label], completed=done, total=total)

        return run_reproduction(config, workers=workers, scheduler=scheduler,
                                progress=on_progress, log=lambda m: progress.console.log(m))
