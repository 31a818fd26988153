"""``flexmpc identify``: pulse-train identification of the NARX network on the twin or a log."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc._limits import DEFAULT_FORCE_RANGE_N, DEFAULT_MAX_SPLIT_N, MAX_SENSOR_FILTER_S
from flexmpc.cli._machine import DEFAULT_CLIENT, ClientOptions, TareOpt, client_options
from flexmpc.cli._options import PlantOpt, SeedOpt, finite, voltage_pair_opt
from flexmpc.cli._times import time_help
from flexmpc.errors import InputError

#: Fewest and most pulse-train samples (and dataset rows): 2 s to 10,000 s at 10 ms.
MIN_SAMPLES, MAX_SAMPLES = 200, 1_000_000

HELP = """Identify the NARX network (paper Section III-B): pulse-train excitation on the twin (or
a user's CSV/Parquet log), 80/20 chronological split, Levenberg-Marquardt fit, test RMSE.

By default the excitation covers the working space: a short static sweep finds the commands
that give 6-20 N at each end with the two ends up to 4 N apart (--force-range-N, --max-split-N),
and the pulse train excites that region. --inner-range-V/--outer-range-V excite an explicit box
instead (the paper's: 4 5.5 and 0.5 1.5).

""" + time_help("identify") + """

Examples:

  flexmpc identify --samples 50000 --seed 0 --out m.npz --json id.json

  flexmpc identify --force-range-N 8 16 --max-split-N 2 --out m.npz

  flexmpc identify --inner-range-V 4 5.5 --outer-range-V 0.5 1.5 \\
      --out paper_box.npz

  flexmpc identify --plant my_plant.toml --out m.npz --compare \\
      --json id.json --figure fig7.png

  flexmpc identify --data log.parquet --out m.npz --training multi_step

  flexmpc identify --data log.parquet --sensor-filter-s 0.02 --out m.npz

The model file records the loop delay and the dominant lag per end estimated from the
record, and the load cell's filter from a stated source (--sensor-filter-s, the twin's own on
a twin run, else unknown): the data alone cannot split a lag between plant and sensor.
"""


def register(app: typer.Typer) -> None:
    @app.command("identify", help=HELP)
    @client_options
    def identify(
        out: Annotated[Path, typer.Option(help="model file to write, .npz")],
        plant: PlantOpt = None,
        samples: Annotated[
            int, typer.Option(help=f"pulse-train samples (paper: 50000; {MIN_SAMPLES} to {MAX_SAMPLES})",
                              min=MIN_SAMPLES, max=MAX_SAMPLES)
        ] = 50_000,
        seed: SeedOpt = 0,
        data: Annotated[
            Path | None, typer.Option(help="fit to this log instead: .parquet or .csv with the "
                                           "columns time_s, u_inner_V, u_outer_V, force_inner_N, "
                                           "force_outer_N, a row every sample period")
        ] = None,
        json_out: Annotated[Path | None, typer.Option("--json", help="metrics JSON")] = None,
        compare: Annotated[
            bool, typer.Option(help="also fit the multi-step NN (unless --training multi_step), "
                                    "ARX, GP, GMR, MSVR and SVR on the same split and fill table1")
        ] = False,
        training: Annotated[
            str, typer.Option(help="one_step (paper) or multi_step (horizon error)")
        ] = "one_step",
        horizon_steps: Annotated[
            int, typer.Option(help="horizon of multi_step training and the multi-step RMSE",
                              min=1, max=100)
        ] = 7,
        hidden: Annotated[int, typer.Option(help="hidden tanh nodes (paper: 7)", min=1, max=64)] = 7,
        lags: Annotated[
            int | None, typer.Option(help="NARX lags n_y = n_u (default: the record's loop "
                                          "delay + 1, at least 2; paper: 2)", min=1, max=20)
        ] = None,
        restarts: Annotated[int, typer.Option(help="seeded LM restarts", min=1, max=20)] = 3,
        max_iter: Annotated[
            int, typer.Option(help="LM iterations per restart", min=0, max=5000)
        ] = 150,
        test_fraction: Annotated[
            float, typer.Option(help="final fraction for testing",
                                callback=finite("--test-fraction", 0.0, 0.9, lo_open=True))
        ] = 0.2,
        figure: Annotated[
            Path | None, typer.Option(help="PNG like the paper's Fig. 7")
        ] = None,
        save_data: Annotated[
            Path | None, typer.Option(help="write the record, .parquet or .csv")
        ] = None,
        force_range_n: Annotated[
            tuple[float, float],
            typer.Option("--force-range-N", help="forces to hold at each end, LOW HIGH, N"),
        ] = DEFAULT_FORCE_RANGE_N,
        max_split_n: Annotated[
            float,
            typer.Option("--max-split-N", help="largest difference between the two ends, N"),
        ] = DEFAULT_MAX_SPLIT_N,
        inner_range_v: voltage_pair_opt(
            "--inner-range-V", "explicit pulse amplitudes of the inner VCA, LOW HIGH, V (no sweep)"
        ) = None,
        outer_range_v: voltage_pair_opt(
            "--outer-range-V", "explicit pulse amplitudes of the outer VCA, LOW HIGH, V (no sweep)"
        ) = None,
        sensor_filter_s: Annotated[
            float | None,
            typer.Option("--sensor-filter-s",
                         help="the load-cell conditioner's filter time constant, s (its setting; "
                              f"0 to {MAX_SENSOR_FILTER_S:g}): recorded as the sensor's share of "
                              "the loop's lag. Default: the twin's own on a twin run, else "
                              "unknown; the data cannot tell it",
                         callback=finite("--sensor-filter-s", 0.0, MAX_SENSOR_FILTER_S)),
        ] = None,
        progress: Annotated[bool, typer.Option(help="progress bar over LM iterations")] = True,
        machine: Annotated[
            str | None, typer.Option(help="identify on this machine, opc.tcp://HOST:PORT: the "
                                          "excitation runs under the supervisor")
        ] = None,
        client: ClientOptions = DEFAULT_CLIENT,  # --cert ... --timeout-s (client_options)
        tare: TareOpt = None,
    ) -> None:
        # lazy: the identification (numpy, numba) loads only when the command runs
        import dataclasses

        from flexmpc._io import write_json
        from flexmpc.cli._common import check_outputs, load_plant_params
        from flexmpc.ident import NarxConfig, identify_on_data, read_dataset, write_dataset
        from flexmpc.ident.chain import describe_chain
        from flexmpc.ident.excitation import PAPER_RANGES_V
        from flexmpc.ident.identify import (
            PAPER_LAGS,
            data_loop_delay,
            default_lags,
            excitation_data,
        )
        from flexmpc.ident.region import find_command_region
        from flexmpc.plant import FlexurePrinterTwin

        check_outputs(
            {"--data": data, "--plant": plant},
            {"--out": (out, (".npz",)), "--json": (json_out, (".json",)),
             "--figure": (figure, (".png",)), "--save-data": (save_data, (".parquet", ".csv"))},
        )
        if sum(x is not None for x in (data, plant, machine)) > 1:
            raise InputError("give one of --data, --plant and --machine")
        try:
            config = NarxConfig(hidden=hidden, restarts=restarts, max_iter=max_iter, seed=seed,
                                training=training, horizon_steps=horizon_steps,
                                n_y=lags or PAPER_LAGS, n_u=lags or PAPER_LAGS)
        except InputError as exc:  # "max_iter must be ..." -> "--max-iter must be ..."
            msg = str(exc)
            name = msg.split(" ", 1)[0]
            if name in ("n_y", "n_u"):
                name = "lags"
            raise InputError(f"--{name.replace('_', '-')}{msg[len(name):]}") from None
        if data is not None:
            record = read_dataset(data, max_samples=MAX_SAMPLES, what="--data")
        elif machine is not None:
            record = _record_on_machine(
                machine, tare=tare, force_range_n=force_range_n, max_split_n=max_split_n,
                ranges=None if inner_range_v is None and outer_range_v is None else
                (inner_range_v or PAPER_RANGES_V[0], outer_range_v or PAPER_RANGES_V[1]),
                samples=samples, seed=seed,
                save_data=save_data or out.with_name(f"{out.stem}.data.parquet"),
                client=client,
            )
            save_data = None  # written, validated, by the machine record
        else:
            twin = FlexurePrinterTwin(load_plant_params(plant), seed=seed)
            lo_n, hi_n = force_range_n
            if not (0.5 <= lo_n < hi_n <= 100.0):
                raise InputError(f"--force-range-N {lo_n} {hi_n} must satisfy 0.5 <= LOW < HIGH "
                                 "<= 100 N")
            if not 0.0 <= max_split_n <= 50.0:
                raise InputError(f"--max-split-N {max_split_n} must be in [0, 50] N")
            region = None
            if inner_range_v is None and outer_range_v is None:
                region = find_command_region(twin, force_range_n, max_split_n, seed=seed)
                ranges = region.box_V
            else:
                ranges = (inner_range_v or PAPER_RANGES_V[0], outer_range_v or PAPER_RANGES_V[1])
                for opt, (lo, hi), k in (("--inner-range-V", ranges[0], 0),
                                         ("--outer-range-V", ranges[1], 1)):
                    lim = twin.input_limits_V[k]
                    if not (lim[0] <= lo < hi <= lim[1]):
                        raise InputError(
                            f"{opt} {lo} {hi} must satisfy {lim[0]} <= LOW < HIGH <= {lim[1]} "
                            "(the amplifier's range)"
                        )
            record = excitation_data(twin, n_samples=samples, seed=seed, ranges_V=ranges,
                                     region=region)
        if save_data is not None:
            write_dataset(record, save_data)
        delay = data_loop_delay(record)["periods"]
        chosen = lags if lags is not None else default_lags(delay)
        config = dataclasses.replace(config, n_y=chosen, n_u=chosen)
        lag_choice = {"lags": chosen, "rule": "given (--lags)" if lags is not None else
                      "the loop delay + 1, at least 2" if delay is not None else
                      "the paper's 2 (the loop delay not known)",
                      "loop_delay_periods": delay}
        res = identify_on_data(record, config=config, test_fraction=test_fraction,
                               progress=progress, sensor_filter_s=sensor_filter_s)
        summary = dict(res.metrics)
        summary["config"] = dataclasses.asdict(config)
        summary["lag_choice"] = lag_choice
        summary["model_file"] = str(out)
        if compare:
            from flexmpc.ident.comparison import compare_models

            summary["table1"] = compare_models(res, seed=seed)
            res.model.metadata_["metrics"] = {**res.model.metadata_["metrics"],
                                              "table1": summary["table1"]}
        res.model.save(out)
        if figure is not None:
            from flexmpc.report.figures_ident import plot_identification

            plot_identification(res.test.time_s, res.test.y, res.model.predict(res.test.u,
                                res.test.y), figure, lag=res.model.max_lag)
            summary["figure"] = str(figure)
        if json_out is not None:
            from flexmpc._json import jsonable

            write_json(json_out, jsonable(summary))
        one = summary["one_step_rmse_N"]
        typer.echo(
            f"one-step test RMSE {one['mean']:.4f} N (inner {one['per_output'][0]:.4f}, outer "
            f"{one['per_output'][1]:.4f}); {config.horizon_steps}-step "
            f"{summary['multi_step_rmse_N']['mean']:.4f} N; free run "
            f"{summary['free_run_rmse_N']['mean']:.4f} N; fit {summary['fit_time_s']:.1f} s "
            f"-> {out}"
        )
        reg = res.model.metadata_["region"]
        typer.echo(
            f"region: inner {reg['box_V'][0][0]:.3f}-{reg['box_V'][0][1]:.3f} V, outer "
            f"{reg['box_V'][1][0]:.3f}-{reg['box_V'][1][1]:.3f} V for "
            f"{reg['force_range_N'][0]:g}-{reg['force_range_N'][1]:g} N, split up to "
            f"{reg['max_split_N']:g} N ({reg['source']})"
            + (f"; {len(reg['unreachable_N'])} boundary points unreachable"
               if reg["unreachable_N"] else "")
        )
        typer.echo(f"chain: {describe_chain(res.model.metadata_)}")
        typer.echo(f"lags: {chosen} ({lag_choice['rule']})")
        for band in summary.get("one_step_rmse_by_band_N", []):
            lo_b, hi_b = band["band_N"]
            cells = " / ".join("-" if v is None else f"{v:.4f}" for v in band["rmse_N"])
            typer.echo(f"  {lo_b:5.1f}-{hi_b:5.1f} N: one-step RMSE {cells} N (n {band['n']})")
        for row in summary.get("table1", []):
            typer.echo(
                f"  {row['model']:<8} RMSE {row['rmse_N']:.4f} N  fit {row['fit_time_s']:.2f} s  "
                f"predict {row['predict_time_s']:.4f} s"
            )


def _record_on_machine(url, *, tare, force_range_n, max_split_n, ranges, samples, seed, save_data,
                       client):
    """The identification record of ``identify --machine``, written as a validated dataset."""
    from flexmpc.cli._machine import open_machine
    from flexmpc.runtime.identify_machine import record_on_machine, write_machine_dataset
    from flexmpc.runtime.machine import MachineConnectionError
    from flexmpc.runtime.tare import Tare, TaredMachine

    lo_n, hi_n = force_range_n
    if not (0.5 <= lo_n < hi_n <= 100.0):
        raise InputError(f"--force-range-N {lo_n} {hi_n} must satisfy 0.5 <= LOW < HIGH <= 100 N")
    tare_record = Tare.load(tare) if tare is not None else None
    target = open_machine(url, client)
    if tare_record is not None:
        target = TaredMachine(target, tare_record)
    try:
        target.connect()
        record, run = record_on_machine(
            target, force_range_N=force_range_n, max_split_N=max_split_n, ranges_V=ranges,
            n_samples=samples, seed=seed, tare=tare_record, name=url,
        )
    except MachineConnectionError as exc:
        typer.echo(f"flexmpc: identify failed: {exc}", err=True)
        raise SystemExit(1) from None
    finally:
        target.close()
    write_machine_dataset(record, save_data)
    eng = run.get("engagement", {})
    typer.echo(
        f"excitation on {url}: {record.n_samples} samples, forces "
        f"{record.y.min():.2f}-{record.y.max():.2f} N, hand-over at "
        f"{eng.get('handover_s', float('nan')):.2f} s, final state {run['final_state']} "
        f"-> {save_data}", err=True,
    )
    return read_dataset_checked(save_data)


def read_dataset_checked(path):
    """The dataset as ``identify --data`` reads it."""
    from flexmpc.ident import read_dataset

    return read_dataset(path, max_samples=MAX_SAMPLES)
