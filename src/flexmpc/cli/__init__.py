"""The ``flexmpc`` command line: parses, loads configuration, calls the library; no logic.

Each command lives in its own module under :mod:`flexmpc.cli` with a ``register(app)`` function;
:data:`COMMAND_MODULES` lists them.  Bad usage or input exits with status 2, a failed run with 1.
Every command's help renders as written (:mod:`flexmpc.cli._help`).
"""

from __future__ import annotations

import functools
import importlib
import sys
from collections.abc import Callable
from typing import Any

import typer

from flexmpc.cli._help import LiteralHelpCommand, LiteralHelpGroup
from flexmpc.errors import InputError

__all__ = ["app", "main"]

COMMAND_MODULES = (
    "simulate",
    "demo",
    "identify",
    "serve_twin",
    "run",
    "tare",
    "certs",
    "compare",
    "tune_pid",
    "reproduce",
    "bench",
    "export_c",
    "export_onnx",
    "hmi",
)

app = typer.Typer(
    name="flexmpc",
    help=(
        "Neural-network-based adaptive MPC for flexure-based roll-to-roll contact printing "
        "(after Yan & Du, IEEE/ASME Trans. Mechatronics, 2022)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=LiteralHelpGroup,
)

for _name in COMMAND_MODULES:
    importlib.import_module(f"flexmpc.cli.{_name}").register(app)


def _paths_checked_first(name: str, command: Callable[..., Any]) -> Callable[..., Any]:
    """``command`` with every path option checked first (:func:`~flexmpc.cli._common.
    check_path_options`): the one check of path names for every file option of every command."""

    @functools.wraps(command)
    def checked(*args: Any, **kwargs: Any) -> Any:
        # lazy: the loaders' module (numpy, the twin) only once a command runs
        from flexmpc.cli._common import check_path_options

        check_path_options(typer.main.get_command(app).commands[name].params, kwargs)
        return command(*args, **kwargs)

    return checked


for _info in app.registered_commands:
    _info.callback = _paths_checked_first(_info.name, _info.callback)
    if _info.cls in (None, typer.core.TyperCommand):  # typer's default: help as written
        _info.cls = LiteralHelpCommand


def cli_message(exc: InputError) -> str:
    """The message of ``exc`` with its library parameter (its first mention) named as the option."""
    import re

    from flexmpc.cli._options import FLAGS

    msg = str(exc)
    params = getattr(exc, "param", None) or ()
    for param in (params,) if isinstance(params, str) else params:
        flag = FLAGS.get(param)
        if flag:
            msg = re.sub(rf"(?<![\w-]){re.escape(param)}(?![\w-])", flag, msg, count=1)
    return msg


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexmpc`` console script."""
    try:
        app(args=argv, standalone_mode=False)
    except InputError as exc:
        typer.echo(f"flexmpc: error: {cli_message(exc)}", err=True)
        return 2
    except SystemExit as exc:
        return int(exc.code or 0)
    except KeyboardInterrupt:
        typer.echo("flexmpc: interrupted", err=True)
        return 130
    except Exception as exc:
        # the parser's usage errors (click's, vendored or not) carry exit_code 2 and show()
        if hasattr(exc, "exit_code") and hasattr(exc, "show"):
            exc.show()
            return int(exc.exit_code)
        if type(exc).__name__ == "Abort":
            return 1
        raise
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
