"""``import flexmpc.cli`` stays light: the heavy libraries load only when a command runs."""

from __future__ import annotations

import subprocess
import sys

#: Imported by some command when it runs, never by the import of the command line.
HEAVY = ("numba", "asyncua", "pyarrow", "matplotlib")


def test_import_flexmpc_cli_loads_no_heavy_module():
    code = (f"import sys, flexmpc.cli; print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
