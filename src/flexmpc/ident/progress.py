"""A progress bar over Levenberg-Marquardt iterations (rich, on stderr)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from flexmpc.ident.config import NarxConfig
from flexmpc.ident.narx import FitCallback

__all__ = ["lm_progress"]


@contextlib.contextmanager
def lm_progress(config: NarxConfig) -> Iterator[FitCallback]:
    """Yield a fit callback that advances a bar over ``restarts * max_iter`` (+ multi-step) steps.

    A restart that stops early jumps the bar to the start of the next one.
    """
    # lazy: rich only for progress display, which is optional
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    per = config.max_iter
    total = config.restarts * per
    if config.training == "multi_step":
        total += config.multi_step_max_iter
    with Progress(
        TextColumn("[bold]LM[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=False,
    ) as bar:
        task = bar.add_task("fit", total=total)

        def cb(stage: str, restart: int, it: int, cost: float, val: float | None, mu: float) -> None:
            base = restart * per if stage == "one_step" else config.restarts * per
            v = "" if val is None else f" val {val:.4g}"
            bar.update(
                task,
                completed=base + it,
                description=f"{stage} #{restart + 1} cost {cost:.4g}{v} mu {mu:.1e}",
            )

        yield cb
        bar.update(task, completed=total)
