"""``flexmpc bench``: controller-step and twin speed, against peers, in one run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import SeedOpt
from flexmpc.cli._times import time_help

HELP = """Time one control step of the default adaptive NN-MPC (numba, M = 2, P = 7,
Gauss-Newton) against its numpy reference, the Gauss-Newton kernel, the paper's gradient
descent (N = 100), CasADi + IPOPT on the identical cost and the exported C step, all on the
same problems recorded from a closed loop on the twin; the cost each reaches against a
converged optimum; the twin's and the closed loop's periods per second; and the Table VI grid
(M 1-10, P 1-20) of the gradient-descent step.  Prints a table; --json writes all.

Without --model a network is fitted on the twin first (a few seconds).  IPOPT needs the
optional extra "bench" (casadi); the C step needs a C compiler (cc).  Timings are wall times
on this machine, shared with whatever else runs: compare ratios within one run.

""" + time_help("bench") + """

Examples:

  flexmpc bench --quick

  flexmpc bench --model m.npz --json bench.json
"""


def register(app: typer.Typer) -> None:
    @app.command("bench", help=HELP)
    def bench(
        json_out: Annotated[Path | None, typer.Option("--json", help="results JSON")] = None,
        quick: Annotated[
            bool, typer.Option(help="fewer problems and a coarse Table VI grid (seconds)")
        ] = False,
        model: Annotated[
            Path | None, typer.Option(help="identified model, .npz (default: fit one)")
        ] = None,
        seed: SeedOpt = 0,
    ) -> None:
        import dataclasses

        from flexmpc._io import write_json
        from flexmpc.bench import BenchConfig, format_table, format_table6, run_bench
        from flexmpc.cli._common import check_outputs, load_model

        check_outputs({"--model": model}, {"--json": (json_out, (".json",))})
        net = load_model(model)
        cfg = dataclasses.replace(BenchConfig.quick() if quick else BenchConfig(), seed=seed)
        result = run_bench(net, cfg, progress=lambda msg: typer.echo(f"... {msg}", err=True))
        result["command"] = "flexmpc bench" + (" --quick" if quick else "") + (
            f" --model {model}" if model is not None else "") + (
            f" --seed {seed}" if seed else "")
        typer.echo(format_table(result))
        typer.echo("")
        typer.echo("Table VI grid, numba gradient-descent step (N = 100) median µs "
                   "(rows M, columns P):")
        typer.echo(format_table6(result))
        if json_out is not None:
            write_json(json_out, result)
            typer.echo(f"-> {json_out}")
