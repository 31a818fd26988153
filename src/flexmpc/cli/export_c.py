"""``flexmpc export-c``: C99 source of the adaptive NN-MPC step for embedded targets."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import PlantOpt
from flexmpc.control.specs import C_EXPORTABLE

HELP = """Write C99 source and header of the NN-MPC step (default: the adaptive controller)
with the model's weights and sizes fixed in: no heap, only libm, an API of init, reset, step
(measurement and reference preview to command) and the bias state; and a README.

Covers """ + ", ".join(C_EXPORTABLE) + """ (each by its solver, Gauss-Newton or gradient
descent), with their settings (--config C.toml, its [controller] table).  Command limits are
the twin's unless --plant says otherwise.

Examples:

  flexmpc export-c --model m.npz --out c_step/

  flexmpc export-c --model m.npz --out c_step/ --controller adaptive-gd

--out is created if missing; an existing directory that flexmpc did not make and that holds
files (e.g. a README.md of yours) is refused unless --force.
"""


def register(app: typer.Typer) -> None:
    @app.command("export-c", help=HELP)
    def export_c(
        model: Annotated[Path, typer.Option(help="identified model, .npz")],
        out: Annotated[Path, typer.Option(help="directory to write the C files into")],
        controller: Annotated[
            str, typer.Option(help="one of " + ", ".join(C_EXPORTABLE))
        ] = "adaptive",
        config: Annotated[
            Path | None, typer.Option(help="controller settings, TOML [controller]")
        ] = None,
        plant: PlantOpt = None,  # whose command limits apply
        force: Annotated[
            bool, typer.Option(help="write into an existing directory flexmpc did not make")
        ] = False,
    ) -> None:
        from flexmpc._io import check_distinct, prepare_output_dir
        from flexmpc.cli._common import load_controller_config, load_model, load_plant_params
        from flexmpc.codegen import write_c
        from flexmpc.control.registry import make_controller
        from flexmpc.errors import InputError

        if out.exists() and not out.is_dir():
            raise InputError(f"--out {str(out)!r} exists and is not a directory")
        from flexmpc.codegen.c_step import CSource

        check_distinct(
            {"--model": model, "--config": config, "--plant": plant},
            {f"--out ({n})": out / n
             for n in (CSource.HEADER_NAME, CSource.SOURCE_NAME, CSource.README_NAME)},
        )
        if controller not in C_EXPORTABLE:
            raise InputError(
                f"--controller {controller!r}: the C export covers {', '.join(C_EXPORTABLE)}"
            )
        settings = load_controller_config(config)
        params = load_plant_params(plant)
        limits = tuple(zip(params.command_min_V, params.command_max_V, strict=True))
        ctrl = make_controller(controller, model=load_model(model), config=settings,
                               input_limits_V=limits)
        prepare_output_dir(out, "--out", force=force)
        paths = write_c(ctrl, out, model_name=model.name)
        for p in paths:
            typer.echo(f"-> {p}")

