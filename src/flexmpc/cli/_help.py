"""Help that renders as it is written, for every command: the one place help text is prepared.

Typer renders the help of a command and of each option as rich markup, so that ``[plant]`` or
``flexmpc[onnx]`` would be taken for a style tag and vanish; it keeps the line breaks of the
source after the first paragraph, which the terminal's width then breaks again.  The command
classes here (:class:`LiteralHelpCommand`, :class:`LiteralHelpGroup`; ``flexmpc.cli`` gives
them to every command) prepare the text once, when the command is built:

- with rich markup, every help text is escaped (:func:`rich.markup.escape`): it renders as
  written;
- a paragraph of prose (blank lines separate paragraphs) is one line, wrapped to the terminal;
- a paragraph whose lines are all indented -- the example command lines -- keeps its lines as
  they are; typer's plain formatter (without rich) is told so by ``\\b``.

An example line is at most :data:`MAX_EXAMPLE_CHARS` characters with its indentation (a longer
command goes on over lines ending in `` \\``), so that an 80-column terminal shows it whole and
it can be pasted into a shell.
"""

from __future__ import annotations

import re
from typing import Any

import typer.core

__all__ = ["MAX_EXAMPLE_CHARS", "LiteralHelpCommand", "LiteralHelpGroup", "example_lines",
           "literal_help", "paragraphs"]

#: Longest example line, indentation included: what an 80-column terminal shows of a help
#: text on one line (typer pads it by a column on each side).
MAX_EXAMPLE_CHARS = 78


def paragraphs(text: str) -> list[str]:
    """The paragraphs of ``text`` (separated by blank lines), without the blank lines."""
    return [p for p in re.split(r"\n[ \t]*\n", text.strip("\n")) if p.strip()]


def is_block(paragraph: str) -> bool:
    """Whether every line of ``paragraph`` is indented: a block kept line by line (examples)."""
    return all(line[:1] in (" ", "\t") for line in paragraph.splitlines())


def example_lines(text: str) -> list[str]:
    """The lines of the indented blocks of a help text (its example command lines)."""
    return [line for p in paragraphs(text) if is_block(p) for line in p.splitlines()]


def literal_help(text: str | None, markup_mode: str | None) -> str | None:
    """``text`` prepared for typer's renderer of ``markup_mode`` so that it shows as written.

    Parameters
    ----------
    text : str or None
        A command's help, as declared (``None``: none).
    markup_mode : {"rich", None} or str
        The command's ``rich_markup_mode`` where rich renders it, ``None`` for typer's plain
        formatter; another mode (markdown) is left alone.

    Returns
    -------
    str or None
        The text to give typer.
    """
    if not text or markup_mode not in ("rich", None):
        return text
    import inspect

    pars = paragraphs(inspect.cleandoc(text))
    if markup_mode is None:  # the plain formatter rewraps every paragraph but one after \b
        return "\n\n".join(f"\b\n{p}" if is_block(p) else p for p in pars)
    from rich.markup import escape

    out = [escape(p) if is_block(p) else escape(" ".join(x.strip() for x in p.splitlines()))
           for p in pars]
    # typer dedents the text after the first paragraph as a docstring, its first line aside:
    # a blank first line keeps a heading at column 0 and the examples indented below it
    return out[0] + ("\n\n\n" + "\n\n".join(out[1:]) if out[1:] else "")


def literal_option_help(text: str | None, markup_mode: str | None) -> str | None:
    """An option's help escaped for rich markup (typer joins its lines itself)."""
    if not text or markup_mode != "rich":
        return text
    from rich.markup import escape

    return escape(text)


def _prepare(command: Any) -> None:
    mode = command.rich_markup_mode if typer.core.HAS_RICH else None
    command.help = literal_help(command.help, mode)
    command.epilog = literal_help(command.epilog, mode)
    for param in command.params:
        if getattr(param, "help", None):
            param.help = literal_option_help(param.help, mode)


class LiteralHelpCommand(typer.core.TyperCommand):
    """A typer command whose help and options' help render as written (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _prepare(self)


class LiteralHelpGroup(typer.core.TyperGroup):
    """The typer group of :class:`LiteralHelpCommand`: its own help prepared the same way."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _prepare(self)
