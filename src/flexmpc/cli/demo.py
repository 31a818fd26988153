"""``flexmpc demo``: the most complete end-to-end job the project can do, on the embedded twin."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

HELP = """The main job end to end on the embedded twin; writes its figures and summary to --out.

Examples:

  flexmpc demo --out demo_out

  flexmpc demo --quick --out /tmp/demo
"""


def register(app: typer.Typer) -> None:
    @app.command("demo", help=HELP)
    def demo(
        out: Annotated[Path, typer.Option(help="output directory")] = Path("demo_out"),
        quick: Annotated[bool, typer.Option(help="shorter runs")] = False,
        seed: Annotated[int, typer.Option(help="seed of the twin and the excitation")] = 0,
    ) -> None:
        from flexmpc.demo import run_demo

        run_demo(out, quick=quick, seed=seed, echo=typer.echo)
