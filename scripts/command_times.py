"""Write the table of measured command times into ``docs/performance.md``.

The table is ``flexmpc.cli._times.markdown_table()`` (the same figures each command's
``--help`` states); it replaces the one under "How long the commands take".  Usage:
``python scripts/command_times.py`` (rewrites the page) or ``--check`` (exit 1 if the page
differs).  ``tests/cli/test_times.py`` runs the check.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from flexmpc.cli._times import markdown_table

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "performance.md"
#: The table on the page: its header row and every table row after it.
TABLE = re.compile(r"^\| command \| run \|.*\n(?:\|.*\n?)*", re.M)


def rendered(text: str) -> str:
    """``text`` (the page) with its table of command times replaced by the current one."""
    if len(TABLE.findall(text)) != 1:
        raise SystemExit(f"{PAGE}: expected one table of command times")
    return TABLE.sub(markdown_table() + "\n", text)


def main(argv: list[str]) -> int:
    text = PAGE.read_text(encoding="utf-8")
    new = rendered(text)
    if "--check" in argv:
        if new != text:
            print(f"{PAGE} is out of date: run python scripts/command_times.py", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
