"""docs/testing.md's table of wall-clock tests names exactly the tests marked `wallclock`, each
with a bound and a reason, and each marker carries its reason beside it; every property test's
example count scales with the hypothesis profile."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "testing.md"


def _is_wallclock(node: ast.expr) -> bool:
    """``pytest.mark.wallclock`` (also called, or in a list)."""
    if isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, (ast.List, ast.Tuple)):
        return any(_is_wallclock(e) for e in node.elts)
    return isinstance(node, ast.Attribute) and node.attr == "wallclock"


def marked() -> dict[str, int]:
    """Every wall-clock test as ``path::name`` (a whole module as ``path``) -> its marker's
    line."""
    found = {}
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        rel = path.relative_to(ROOT).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.Assign) and any(
                    isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets):
                if _is_wallclock(node.value):
                    found[rel] = node.lineno
            elif isinstance(node, ast.FunctionDef):
                for dec in node.decorator_list:
                    if _is_wallclock(dec):
                        found[f"{rel}::{node.name}"] = dec.lineno
    return found


def listed() -> dict[str, list[str]]:
    """The rows of the wall-clock table: the test -> its cells (bound, measured, why)."""
    text = DOC.read_text(encoding="utf-8")
    section = text.split("### The wall-clock tests", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `(tests/[^`]+)`[^|]*\|(.*)\|\s*$", line)
        if m:
            rows[m.group(1)] = [c.strip() for c in m.group(2).split("|")]
    return rows


def test_the_table_lists_exactly_the_marked_tests_with_a_bound_and_a_reason():
    found, rows = marked(), listed()
    assert found, "no test is marked wallclock"
    assert sorted(rows) == sorted(found)
    for name, cells in rows.items():
        assert len(cells) == 3 and all(cells), (name, cells)


def test_every_marker_has_its_reason_beside_it():
    for name, lineno in marked().items():
        lines = (ROOT / name.split("::")[0]).read_text(encoding="utf-8").splitlines()
        near = lines[max(0, lineno - 3): lineno]  # the marker's line and the two above it
        assert any("#" in line for line in near), f"{name}: no reason beside its marker"


def test_the_marker_is_registered():
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert re.search(r'"wallclock: [^"]+"', text)


def test_property_tests_take_their_example_counts_through_the_profile():
    """A count written as a literal number would stay that number in the thorough profile:
    every count goes through ``examples()`` (tests/conftest.py)."""
    literal = re.compile(r"max_examples\s*=\s*\d")
    found = [f"{p.relative_to(ROOT)}:{i}"
             for p in sorted((ROOT / "tests").rglob("*.py")) if p.name != "conftest.py"
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if literal.search(line)]
    assert not found, found
