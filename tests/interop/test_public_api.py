"""The public API: every name documented and in ``__all__``, a light import, docs/api.md current."""

from __future__ import annotations

import importlib.util
import inspect
import subprocess
import sys
import types
from pathlib import Path

import pytest

import flexmpc

ROOT = Path(__file__).resolve().parents[2]


def _api_docs():
    spec = importlib.util.spec_from_file_location("api_docs", ROOT / "scripts" / "api_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _public_modules():
    gym = pytest.importorskip("flexmpc.gym")
    return [flexmpc, gym]


def test_every_public_name_is_in_all_and_resolves():
    for mod in _public_modules():
        public = {
            n for n in dir(mod)
            if not n.startswith("_") and not isinstance(getattr(mod, n), types.ModuleType)
        }
        assert public <= set(mod.__all__), f"{mod.__name__}: not in __all__: {public - set(mod.__all__)}"
        for n in mod.__all__:
            getattr(mod, n)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        flexmpc.no_such_name  # noqa: B018
    for n in ("FlexurePrinterTwin", "PlantParams", "NarxNet", "identify_on_plant",
              "make_controller", "simulate_closed_loop", "SimResult", "export_onnx"):
        assert n in flexmpc.__all__


def _needs_sections(obj) -> tuple[str, ...]:
    """The numpydoc sections a public object's docstring must have."""
    if inspect.isclass(obj):
        if issubclass(obj, BaseException):
            return ()
        return ("Parameters", "Attributes")  # either one
    params = [p for p in inspect.signature(obj).parameters.values() if p.name != "self"]
    return ("Parameters",) if params else ()


def test_every_public_name_and_method_has_a_numpydoc_docstring():
    members = _api_docs().public_members
    missing = []
    for mod in _public_modules():
        for n in mod.__all__:
            obj = getattr(mod, n)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue  # __version__, ENV_ID and other constants, documented with #:
            doc = inspect.getdoc(obj) or ""
            if not doc.strip():
                missing.append(f"{n}: no docstring")
                continue
            need = _needs_sections(obj)
            if need and not any(f"{s}\n---" in doc for s in need):
                missing.append(f"{n}: no {' or '.join(need)} section")
            if inspect.isfunction(obj) and "Returns\n---" not in doc:
                missing.append(f"{n}: no Returns section")
            if inspect.isclass(obj):
                for m, member in members(obj):
                    if not (inspect.getdoc(member) or "").strip():
                        missing.append(f"{n}.{m}: no docstring")
    assert not missing, "\n".join(missing)


def test_import_flexmpc_loads_no_heavy_module():
    code = ("import sys, flexmpc; heavy = [m for m in ('numba', 'scipy', 'pandas', 'matplotlib', "
            "'flexmpc.plant', 'flexmpc.sim') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_docs_api_md_is_generated_from_the_docstrings():
    api = _api_docs()
    page = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    assert page == api.render(), "docs/api.md is out of date: run python scripts/api_docs.py"
    for n in flexmpc.__all__[1:]:
        assert f"`{n}" in page
    # the observation vector of the environment is documented on the page
    for name in ("force_inner_N", "ref_outer_N", "u_outer_V"):
        assert name in page.split("## Gymnasium environment")[1]
