"""docs/design.md names only what exists.

Every code name the page writes in backticks is resolved against the package: a dotted path
(``runtime.decision.TRANSITIONS``, ``Supervisor.step``, ``flexmpc.plant.spec.resolve_plant``)
from a module of that name or a class or function defined in one; a name with an underscore
(``check_number``, ``u0_V``) as a module-level name, a class attribute or a parameter somewhere
in the package. Words (``plant``, ``step``), paths, options and commands are prose.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from functools import cache
from pathlib import Path

import pytest

import flexmpc

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "design.md"
NAME = re.compile(r"^[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*$")
#: Names the page writes that are not the package's.
FOREIGN = {"AssertionError", "None", "O_EXCL", "O_NOFOLLOW", "gymnasium", "__getattr__",
           "__version__"}


@cache
def _modules() -> dict[str, object]:
    out = {"flexmpc": flexmpc}
    for info in pkgutil.walk_packages(flexmpc.__path__, "flexmpc."):
        if info.name.startswith("flexmpc.gym") or info.name.endswith("__main__"):
            continue  # the optional gymnasium; the command line's entry point
        out[info.name] = importlib.import_module(info.name)
    return out


@cache
def _index() -> tuple[dict[str, list], set[str]]:
    """Top-level objects by name (modules by their last parts too), and every member,
    field and parameter name defined in the package."""
    objects: dict[str, list] = {}
    members: set[str] = set()
    for mname, mod in _modules().items():
        parts = mname.split(".")
        for i in range(len(parts)):
            objects.setdefault(".".join(parts[i:]), []).append(mod)
        for name, obj in vars(mod).items():
            objects.setdefault(name, []).append(obj)
            members.add(name)
            if getattr(obj, "__module__", None) != mname:
                continue
            if inspect.isclass(obj):
                members.update(dir(obj))
                members.update(getattr(obj, "__dataclass_fields__", {}))
                members.update(getattr(obj, "__annotations__", {}))
                for fn in vars(obj).values():
                    members.update(_params(fn))
            members.update(_params(obj))
    return objects, members


def _params(obj) -> set[str]:
    fn = getattr(obj, "__func__", obj)
    if not callable(fn):
        return set()
    try:
        return set(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return set()


def _resolves(dotted: str) -> bool:
    objects, members = _index()
    parts = dotted.split(".")
    if len(parts) == 1:  # a name, or a word of the machine's interface (an OPC UA node)
        return dotted in objects or dotted in members or dotted in _source_words()
    for i in range(len(parts), 0, -1):
        for base in objects.get(".".join(parts[:i]), []):
            obj = base
            for j, attr in enumerate(parts[i:], start=i):
                owner, obj = obj, getattr(obj, attr, _MISSING)
                if obj is _MISSING:
                    # an instance attribute: a parameter of the class's __init__
                    if j == len(parts) - 1 and inspect.isclass(owner) \
                            and attr in _params(owner.__init__):
                        return True
                    break
            if obj is not _MISSING:
                return True
        if dotted.startswith("flexmpc.") and ".".join(parts[:i]) in _modules():
            break
    return False


_MISSING = object()


@cache
def _source_words() -> set[str]:
    src = Path(flexmpc.__file__).parent
    return {w for f in src.rglob("*.py")
            for w in re.findall(r"\b[A-Za-z_]\w+\b", f.read_text(encoding="utf-8"))}


def _names() -> list[str]:
    out = set()
    for token in re.findall(r"`([^`\n]+)`", PAGE.read_text(encoding="utf-8")):
        token = re.sub(r"\(.*\)$", "", token.strip())  # a call's arguments
        if not NAME.match(token) or token in FOREIGN or token.endswith((".py", ".md", ".json")):
            continue
        if "." in token or "_" in token.strip("_") or token[0].isupper():
            out.add(token)
    return sorted(out)


def test_the_page_names_code():
    names = _names()
    assert len(names) > 60  # the page is read, not skipped
    assert "runtime.decision" in names and "PeriodDecision" in names


@pytest.mark.parametrize("name", _names())
def test_every_name_on_the_page_exists(name):
    assert _resolves(name), f"docs/design.md names `{name}`, which the package does not have"
