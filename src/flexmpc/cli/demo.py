"""``flexmpc demo``: the most complete end-to-end job the project can do, on the embedded twin."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import SeedOpt
from flexmpc.cli._times import time_help

HELP = """The main job end to end on the embedded twin; writes its figures and summary to --out.

""" + time_help("demo") + """

Examples:

  flexmpc demo --out demo_out

  flexmpc demo --quick --out /tmp/demo
"""


def register(app: typer.Typer) -> None:
    @app.command("demo", help=HELP)
    def demo(
        out: Annotated[Path, typer.Option(help="output directory")] = Path("demo_out"),
        quick: Annotated[bool, typer.Option(help="shorter runs")] = False,
        seed: SeedOpt = 0,
        force: Annotated[
            bool, typer.Option(help="write into an existing directory flexmpc did not make")
        ] = False,
    ) -> None:
        from flexmpc._io import prepare_output_dir
        from flexmpc.demo import run_demo

        prepare_output_dir(out, "--out", force=force)
        run_demo(out, quick=quick, seed=seed, echo=typer.echo)
