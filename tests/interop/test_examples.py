"""Every script in ``examples/`` runs (small sizes), writes what it says and reaches its result."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"

#: script -> (extra arguments, [regex each must match in stdout], [files it writes under out])
CASES = {
    "identify_and_control.py": (
        ["--samples", "3000"],
        [r"one-step RMSE on the test split: 0\.0\d\d N",
         r"step reference: RMSE 0\.0\d\d / 0\.0\d\d N"],
        ["identify_and_control.png", "model.npz"],
    ),
    "custom_reference.py": (
        ["--adaptive", "--samples", "3000"],
        [r"pid: RMSE 0\.\d\d\d / 0\.\d\d\d N", r"adaptive: RMSE 0\.0\d\d / 0\.0\d\d N"],
        ["custom_reference_pid.png", "custom_reference_adaptive.png"],
    ),
    "own_plant.py": (
        ["--samples", "5000"],  # 3000 samples fit the stiff stamp's model to only 0.094 N
        [r"stamp 3\.0 MPa, runout 25\.0 um", r"sine reference: RMSE 0\.0\d\d / 0\.0\d\d N"],
        ["own_plant.png", "my_plant.toml"],
    ),
    "gym_random_agent.py": (
        ["--episodes", "2"],
        [r"episode 0: \d+ steps, return -[\d.]+, terminated stroke_limit",
         r"random walk: 500 steps, return -[\d.]+, truncated"],
        [],
    ),
    "onnx_in_do_mpc.py": (
        ["--samples", "3000", "--duration-s", "2"],
        [r"matches onnxruntime to \d\.\de-1[5-9] relative",
         r"RMSE 0\.0\d\d / 0\.0\d\d N settled; IPOPT solved 200 of 200 steps"],
        ["model.onnx", "onnx_in_do_mpc.png"],
    ),
    "run_log_pandas.py": (
        [],
        [r"run\.parquet: \d{3} rows", r"RUNNING->DISARMED: end of the print job"],
        ["run.parquet", "run.png"],
    ),
}


def test_every_example_is_run_here():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(CASES)


def test_examples_take_the_public_names_from_flexmpc():
    """A name ``flexmpc`` exports is used from there, not imported from its module."""
    import ast

    import flexmpc

    for path in sorted(EXAMPLES.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("flexmpc."):
                public = [a.name for a in node.names if a.name in flexmpc.__all__]
                assert not public, f"{path.name}: {public} from {node.module}, not flexmpc"


@pytest.mark.examples
@pytest.mark.parametrize("script", sorted(CASES))
def test_example_runs(script, tmp_path):
    args, patterns, files = CASES[script]
    if script == "run_log_pandas.py":
        args = ["--log", str(tmp_path / "run.parquet")]
    elif script != "gym_random_agent.py":
        args = [*args, "--out", str(tmp_path)]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-W", "error", str(EXAMPLES / script), *args],
        capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300,
    )
    out = proc.stdout
    assert proc.returncode == 0, f"{script} failed:\n{out}\n{proc.stderr[-3000:]}"
    assert "skipped" not in out, f"{script} was skipped: {out}"
    for pattern in patterns:
        assert re.search(pattern, out), f"{script}: no {pattern!r} in\n{out}"
    for name in files:
        path = tmp_path / name
        assert path.is_file() and path.stat().st_size > 0, f"{script} did not write {name}"
        if name.endswith(".png"):
            assert path.read_bytes()[:4] == b"\x89PNG" and path.stat().st_size > 20_000
