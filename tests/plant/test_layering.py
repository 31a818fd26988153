"""The layers import only downwards (DESIGN.md "Package layout")."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "flexmpc"
STDLIB = set(sys.stdlib_module_names)


def _imports(package: str) -> set[str]:
    found: set[str] = set()
    for path in (SRC / package).rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module)
    return found


def test_plant_imports_only_numpy_numba_and_itself():
    for name in _imports("plant"):
        top = name.split(".")[0]
        ok = top in STDLIB or top in ("numpy", "numba") or name.startswith("flexmpc.plant")
        assert ok, f"flexmpc.plant imports {name}"


def test_importing_plant_loads_no_higher_layer():
    code = (
        "import sys, flexmpc.plant; "
        "bad = [m for m in sys.modules if m.startswith('flexmpc.') and not "
        "m.startswith('flexmpc.plant')]; print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize("package", ["plant", "ident", "control"])
def test_lower_layers_never_import_upper_ones(package):
    for name in _imports(package):
        for upper in ("experiments", "runtime", "report", "cli"):
            assert not name.startswith(f"flexmpc.{upper}"), f"flexmpc.{package} imports {name}"
