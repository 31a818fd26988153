"""The layers import as drawn in docs/design.md ("Layers"): every layer pair against one table,
no import cycle between modules, and imports at the top of modules unless the line says why."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"
PKG = SRC / "flexmpc"
DESIGN = SRC.parent / "docs" / "design.md"

#: The base every layer may import: errors, atomic files, the JSON sanitiser, the table writer,
#: the range checks,
#: the machine's command limits, the paper's published values, and the package root (for ``__version__``; its other names load
#: lazily from their own layers).
BASE = frozenset({"errors", "_io", "_json", "_tables", "_validate", "_limits", "_paper",
                  "flexmpc"})

#: Which flexmpc layers each layer may import (besides itself and the base).  A layer is a
#: subpackage (``flexmpc.sim``) or a top-level module (``flexmpc.bench``).  This is the table
#: of docs/design.md; keep the two the same (a test below compares them).
ALLOWED: dict[str, frozenset[str]] = {
    "errors": frozenset(),
    "_io": frozenset(),
    "_json": frozenset(),
    "_validate": frozenset(),
    "_tables": frozenset(),
    "_limits": frozenset(),
    "_paper": frozenset(),
    "plant": frozenset(),
    "narx": frozenset(),
    "ident": frozenset({"narx"}),
    "control": frozenset({"narx"}),
    "sim": frozenset({"plant", "narx", "control", "report"}),
    "codegen": frozenset({"ident", "control"}),
    "checks": frozenset({"plant", "ident", "control"}),
    "tuning": frozenset({"plant", "control", "sim"}),
    "runtime": frozenset({"plant", "ident", "control", "sim"}),
    "experiments": frozenset({"plant", "ident", "control", "sim", "tuning"}),
    "report": frozenset({"control"}),  # figures and pages from arrays and results; the
    # controllers' labels and colours from flexmpc.control.specs
    "gym": frozenset({"plant", "sim"}),
    "hmi": frozenset({"runtime", "sim"}),
    "demo_control": frozenset({"plant", "ident", "control", "sim", "report"}),
    "demo": frozenset({"plant", "ident", "control", "sim", "report", "demo_control"}),
    "bench": frozenset({"plant", "ident", "control", "sim", "codegen"}),
    "cli": frozenset({"plant", "ident", "control", "sim", "codegen", "checks", "tuning",
                      "runtime", "experiments", "report", "demo", "demo_control", "bench",
                      "hmi", "gym"}),
    "__main__": frozenset({"cli"}),
    "flexmpc": frozenset(),  # the package root
}

#: Modules whose imports inside functions are accepted as a whole, with the reason.
DEFERRED_MODULES: dict[str, str] = {
    "flexmpc.cli": "CLI start-up time: each command imports its work when it runs, so "
                   "`flexmpc --help` and argument errors stay fast",
}

#: A stated reason on an import line inside a function: ``# lazy: why`` (at least 10 chars).
LAZY = re.compile(r"#\s*lazy:\s*\S.{9,}")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "flexmpc"


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _resolve(module: str, node: ast.ImportFrom) -> str:
    """The absolute module name of a (possibly relative) ``from`` import."""
    if not node.level:
        return node.module or ""
    is_pkg = MODULES[module].name == "__init__.py"
    base = module.split(".")
    base = base if is_pkg else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str) -> list[tuple[str, int, bool, str]]:
    """Every flexmpc module ``module`` imports: (target, line, inside a function, source
    text of the statement).  ``from pkg import sub`` of a submodule counts as ``pkg.sub``."""
    path = MODULES[module]
    text = path.read_text()
    lines = text.splitlines()
    out: list[tuple[str, int, bool, str]] = []

    def visit(node: ast.AST, in_fn: bool) -> None:
        for ch in ast.iter_child_nodes(node):
            fn = in_fn or isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            src = "\n".join(lines[ch.lineno - 1 : ch.end_lineno]) if hasattr(ch, "lineno") else ""
            if isinstance(ch, ast.Import):
                for a in ch.names:
                    out.append((a.name, ch.lineno, in_fn, src))
            elif isinstance(ch, ast.ImportFrom):
                target = _resolve(module, ch)
                for a in ch.names:
                    sub = f"{target}.{a.name}"
                    out.append((sub if sub in MODULES else target, ch.lineno, in_fn, src))
            visit(ch, fn)

    visit(ast.parse(text), False)
    return out


GRAPH = {m: _imports(m) for m in MODULES}


def test_every_layer_is_in_the_table():
    layers = {_layer(m) for m in MODULES}
    assert layers <= set(ALLOWED), f"layers missing from the table: {sorted(layers - set(ALLOWED))}"


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_each_layer_imports_only_what_the_table_allows(layer):
    bad = []
    for module, imports in GRAPH.items():
        if _layer(module) != layer:
            continue
        for target, line, _, _ in imports:
            if not target.startswith("flexmpc"):
                continue
            dep = _layer(target)
            if dep not in ALLOWED[layer] | BASE | {layer}:
                bad.append(f"{module}:{line} imports {target} ({layer} -> {dep})")
    assert not bad, "\n".join(bad)


def test_no_import_cycle_between_modules():
    edges: dict[str, set[str]] = defaultdict(set)
    for module, imports in GRAPH.items():
        for target, _, _, _ in imports:
            if target in MODULES and target != module:
                edges[module].add(target)
    # depth-first search for a back edge; report the cycle it closes
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def dfs(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t) :] + [t])
            elif t not in state:
                dfs(t)
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            dfs(m)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def _function_imports(tree: ast.AST):
    """Each import inside a function with the first import of the run of imports it is in."""
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            for field in ("body", "orelse", "finalbody"):
                block = getattr(node, field, None)
                if not isinstance(block, list):
                    continue
                first = None
                for stmt in block:
                    if isinstance(stmt, (ast.Import, ast.ImportFrom)):
                        first = first or stmt
                        yield stmt, first
                    else:
                        first = None


def test_imports_sit_at_the_top_unless_a_comment_says_why():
    """An import inside a function needs ``# lazy: reason`` on it or on the line above its run
    of imports (an optional or slow-to-import dependency), or its module in DEFERRED_MODULES."""
    bad = set()
    for module, path in MODULES.items():
        if any(module == d or module.startswith(d + ".") for d in DEFERRED_MODULES):
            continue
        lines = path.read_text().splitlines()
        for stmt, first in _function_imports(ast.parse("\n".join(lines))):
            src = "\n".join(lines[stmt.lineno - 1 : stmt.end_lineno])
            above = lines[first.lineno - 2] if first.lineno > 1 else ""
            if not (LAZY.search(src) or LAZY.search(above)):
                bad.add(f"{path.relative_to(SRC)}:{stmt.lineno}: {src.strip()}")
    assert not bad, "imports inside functions without '# lazy: reason':\n" + "\n".join(sorted(bad))


def test_plant_needs_only_numpy_numba_and_the_standard_library():
    for module, imports in GRAPH.items():
        if _layer(module) != "plant":
            continue
        for target, line, _, _ in imports:
            top = target.split(".")[0]
            ok = (top in sys.stdlib_module_names or top in ("numpy", "numba")
                  or target.startswith("flexmpc"))
            assert ok, f"{module}:{line} imports {target}"


def test_importing_plant_loads_no_other_layer():
    code = (
        "import sys, flexmpc.plant; "
        "ok = ('flexmpc', 'flexmpc.plant', " + ", ".join(f"'flexmpc.{b}'" for b in BASE) + "); "
        "bad = [m for m in sys.modules if m.startswith('flexmpc') and m not in ok and not "
        "m.startswith('flexmpc.plant.')]; print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_design_document_draws_the_same_table():
    """docs/design.md's layer table lists, per layer, the flexmpc layers it imports."""
    text = DESIGN.read_text()
    drawn: dict[str, set[str]] = {}
    for row in re.findall(r"^\| `flexmpc\.([\w, .`]+?)` \|[^|]*\| ([^|]*) \|$", text, re.M):
        names = [n.strip(" `").removeprefix("flexmpc.") for n in row[0].split(",")]
        deps = {d.strip(" `") for d in row[1].split(",") if d.strip(" `") not in ("", "—")}
        for n in names:
            drawn[n] = deps
    want = {k: set(v) for k, v in ALLOWED.items() if k not in ("flexmpc", "__main__")}
    assert drawn == want
