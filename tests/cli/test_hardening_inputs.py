"""Every value range-checked where it is parsed, in physical terms, before any work (issue 13,
items 3 to 6, 9 and 10)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc.cli import main
from flexmpc.errors import InputError
from tests.conftest import examples

_SETTINGS = settings(max_examples=examples(10), deadline=None,
                     suppress_health_check=[HealthCheck.function_scoped_fixture])
OPEN_LOOP = ["simulate", "--controller", "constant", "--u-V", "4.75", "1.0"]


def _profile(path, times, inner, outer):
    rows = "\n".join(f"{t!r},{a!r},{b!r}" for t, a, b in zip(times, inner, outer, strict=True))
    path.write_text("time_s,ref_inner_N,ref_outer_N\n" + rows + "\n")
    return path


# ------------------------------------------------------------------- 3: reference forces
@_SETTINGS
@given(bad=st.one_of(st.floats(-1e12, -1e-3), st.floats(30.0, 1e12)),
       row=st.integers(0, 3), end=st.sampled_from(["inner", "outer"]))
def test_profiles_beyond_the_machines_reach_are_refused(tmp_path_factory, bad, row, end):
    """The twin reaches about 27 / 29 N at its largest command; a profile asking for a negative
    force or more than that is refused, naming the value, before the run."""
    d = tmp_path_factory.mktemp("prof")
    inner, outer = [12.0] * 4, [12.0] * 4
    (inner if end == "inner" else outer)[row] = bad
    p = _profile(d / "p.csv", [0.0, 0.5, 1.0, 1.5], inner, outer)
    js = d / "s.json"
    import io
    from contextlib import redirect_stderr

    err = io.StringIO()
    with redirect_stderr(err):
        rc = main([*OPEN_LOOP, "--reference", str(p), "--json", str(js)])
    assert rc == 2
    assert "N" in err.getvalue() and not js.exists()


@pytest.mark.parametrize("level", ["1e9", "-1", "nan", "inf", "35"])
def test_level_beyond_reach_is_refused(level, capsys):
    assert main([*OPEN_LOOP, "--level-N", level, "--duration-s", "0.1"]) == 2
    assert "--level-N" in capsys.readouterr().err


def test_a_profile_within_reach_runs(tmp_path):
    p = _profile(tmp_path / "p.csv", [0.0, 0.1], [12.0, 13.0], [12.0, 20.0])
    assert main([*OPEN_LOOP, "--reference", str(p)]) == 0


# ----------------------------------------------------------------- 4: bounded work
@pytest.mark.parametrize("argv, option", [
    (["--settle-s", "1e300"], "--settle-s"),
    (["--settle-s", "-1"], "--settle-s"),
    (["--duration-s", "1e300"], "--duration-s"),
    (["--duration-s", "1e-9"], "--duration-s"),
    (["--duration-s", "nan"], "--duration-s"),
    (["--seed", "-1"], "--seed"),
    (["--seed", str(2**64)], "--seed"),
    (["--u-V", "nan", "1"], "--u-V"),
    (["--u-V", "1e300", "1"], "--u-V"),
])
def test_simulate_bounds_time_and_memory_before_it_starts(argv, option, capsys):
    assert main([*OPEN_LOOP, *argv]) == 2
    assert option in capsys.readouterr().err


def test_a_profile_ending_at_1e300_s_is_refused(tmp_path, capsys):
    p = _profile(tmp_path / "p.csv", [0.0, 1e300], [12.0, 12.0], [12.0, 12.0])
    assert main([*OPEN_LOOP, "--reference", str(p)]) == 2
    assert "time_s" in capsys.readouterr().err


def test_identify_samples_and_effort_are_bounded(tmp_path, capsys):
    out = str(tmp_path / "m.npz")
    for argv in (["--samples", "100000000000"], ["--hidden", "100000"], ["--restarts", "1000"],
                 ["--max-iter", "10000000"], ["--test-fraction", "nan"], ["--seed", "-1"]):
        assert main(["identify", "--out", out, *argv]) == 2, argv
        assert argv[0] in capsys.readouterr().err


@pytest.mark.parametrize("settings_toml", [
    "prediction_horizon_steps = 100\ncontrol_horizon_steps = 100\niterations = 100000",
    "iterations = 100000\nprediction_horizon_steps = 20\ncontrol_horizon_steps = 10",
])
def test_controller_work_per_step_is_bounded(small_model_file, tmp_path, capsys, settings_toml):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controller]\n" + settings_toml + "\n")
    rc = main(["simulate", "--model", str(small_model_file), "--controller", "nnmpc",
               "--config", str(cfg), "--duration-s", "0.1"])
    assert rc == 2 and "exceeds" in capsys.readouterr().err


# ----------------------------------------------------------- 5: tracebacks for bad input
@pytest.mark.parametrize("kind", ["binary", "directory", "latin1"])
def test_a_plant_file_that_is_not_toml_text_exits_2(tmp_path, capsys, kind):
    p = tmp_path / "p.toml"
    if kind == "directory":
        p.mkdir()
    elif kind == "binary":
        p.write_bytes(bytes(range(256)))
    else:
        p.write_bytes("[plant]\n# caf\xe9\n".encode("latin-1"))
    assert main([*OPEN_LOOP, "--plant", str(p), "--duration-s", "0.1"]) == 2
    assert "--plant" in capsys.readouterr().err


@pytest.mark.parametrize("command", [
    ["simulate", "--controller", "constant", "--u-V", "4.75", "1.0"],
    ["run", "--machine", "twin", "--controller", "constant", "--u-V", "4.75", "1.0"],
    ["serve-twin", "--insecure"],
    ["identify", "--out", "m.npz"],
    ["compare", "--model", "m.npz", "--json", "t.json"],
    ["demo"],
    ["bench"],
    ["reproduce", "--out", "r"],
])
def test_a_negative_seed_exits_2_in_every_command(command, capsys):
    assert main([*command, "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err


@pytest.mark.parametrize("limits", ["5", "[1, 2, 3]", "[[0, 7]]", "[[7, 0], [-3, 4]]",
                                    '[["a", "b"], [0, 1]]', "[[0, 7], [-3, nan]]"])
@pytest.mark.parametrize("controller", ["pid", "nnmpc"])
def test_input_limits_of_the_wrong_shape_exit_2(small_model_file, tmp_path, capsys, limits,
                                                controller):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[controller]\ninput_limits_V = {limits}\n")
    rc = main(["simulate", "--model", str(small_model_file), "--controller", controller,
               "--config", str(cfg), "--duration-s", "0.1"])
    assert rc == 2
    assert "input_limits_V" in capsys.readouterr().err


# ------------------------------------------------------------ 6: identification of nothing
def _record(n=600, seed=0):
    from flexmpc.ident import excitation_data
    from flexmpc.plant import FlexurePrinterTwin

    return excitation_data(FlexurePrinterTwin(seed=seed), n_samples=n, seed=seed).to_frame()


@settings(max_examples=examples(8), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=st.floats(-5, 20), column=st.sampled_from(
    ["u_inner_V", "u_outer_V", "force_inner_N", "force_outer_N", "all"]))
def test_identify_refuses_data_without_excitation(tmp_path_factory, value, column):
    d = tmp_path_factory.mktemp("noexc")
    frame = _record()
    cols = ["u_inner_V", "u_outer_V", "force_inner_N", "force_outer_N"] if column == "all" \
        else [column]
    for c in cols:
        frame[c] = value
    x = d / "x.csv"
    frame.to_csv(x, index=False)
    out = d / "m.npz"
    assert main(["identify", "--data", str(x), "--out", str(out), "--max-iter", "2",
                 "--restarts", "1", "--no-progress"]) == 2
    assert not out.exists()


def test_identify_refuses_collinear_commands(tmp_path, capsys):
    frame = _record()
    frame["u_outer_V"] = 0.5 * frame["u_inner_V"] - 1.0
    x = tmp_path / "x.csv"
    frame.to_csv(x, index=False)
    assert main(["identify", "--data", str(x), "--out", str(tmp_path / "m.npz"),
                 "--max-iter", "2", "--restarts", "1", "--no-progress"]) == 2
    assert "degenerate" in capsys.readouterr().err


@pytest.mark.parametrize("column, value", [("u_inner_V", 1e200), ("u_outer_V", -50.0),
                                           ("force_inner_N", 1e6), ("force_outer_N", -1e4)])
def test_identify_refuses_data_outside_physical_ranges(tmp_path, capsys, column, value):
    frame = _record()
    frame.loc[17, column] = value
    x = tmp_path / "x.parquet"
    frame.to_parquet(x, index=False)
    assert main(["identify", "--data", str(x), "--out", str(tmp_path / "m.npz"),
                 "--max-iter", "2", "--restarts", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "row 17" in err and column in err and "physical range" in err


# ---------------------------------------------------------------- 9: readable errors
@_SETTINGS
@given(data=st.binary(min_size=0, max_size=4096))
def test_random_bytes_in_a_model_file_are_not_called_pickles(tmp_path_factory, data):
    from flexmpc.ident import NarxNet

    p = tmp_path_factory.mktemp("rnd") / "m.npz"
    p.write_bytes(data)
    for load in (NarxNet.load, lambda q: __import__(
            "flexmpc.runtime.model_file", fromlist=["load_model"]).load_model(q)):
        with pytest.raises(InputError) as err:
            load(p)
        msg = str(err.value)
        if not data.startswith(b"\x80"):
            assert "pickle" not in msg.lower(), msg


def test_run_refuses_a_bad_level_before_connecting(capsys):
    """No server listens on port 9: a check after connecting would say 'run failed'."""
    for argv in (["--level-N", "1e9"], ["--level-N", "-3"], ["--rmse-from-s", "1e300"],
                 ["--hold-s", "0"], ["--max-rate-V-per-s", "inf"]):
        rc = main(["run", "--machine", "opc.tcp://127.0.0.1:9", "--insecure", "--controller",
                   "constant", "--u-V", "4.75", "1.0", *argv])
        err = capsys.readouterr().err
        assert rc == 2, (argv, err)
        assert "run failed" not in err and argv[0] in err
    rc = main(["run", "--machine", "opc.tcp://127.0.0.1:9", "--insecure", "--controller",
               "constant"])
    err = capsys.readouterr().err
    assert rc == 2 and "--u-V" in err and "run failed" not in err


# ----------------------------------------------------- 10: library speaks, CLI maps; -O
def test_library_messages_name_parameters_not_options():
    from flexmpc.control.registry import make_controller

    for name, kwargs, param in (("constant", {}, "u_V"), ("adaptive", {}, "model"),
                                ("nope", {}, "controller")):
        with pytest.raises(InputError) as err:
            make_controller(name, **kwargs)
        assert "--" not in str(err.value) and param in str(err.value)
        assert err.value.param == param


def test_the_cli_names_the_options(capsys):
    assert main(["simulate", "--controller", "constant"]) == 2
    assert "--u-V" in capsys.readouterr().err
    assert main(["simulate", "--controller", "adaptive"]) == 2
    assert "--model" in capsys.readouterr().err


_BROKEN = """
import numpy as np
from flexmpc.checks import check_plant, check_controller, check_model
from flexmpc.checks import ConformanceError
from flexmpc.plant import FlexurePrinterTwin

class NoLimits(FlexurePrinterTwin):
    def __init__(self):
        super().__init__()
        self.input_limits_V = np.array([[1.0, 0.0], [0.0, 1.0]])

class BadController:
    preview_steps = 0
    last_info = None
    def reset(self, y, u): pass
    def step(self, y, r): return np.zeros(2)

class Unfitted:
    n_y = n_u = 2
    max_lag = 2

for check, arg in ((check_plant, (NoLimits(),)), (check_controller, (BadController(),)),
                   (check_model, (Unfitted(),))):
    try:
        check(*arg)
    except ConformanceError as exc:
        print("refused:", exc)
    else:
        raise SystemExit(f"{check.__name__} passed a broken object under -O")
"""


def test_the_checkers_raise_under_python_O():
    proc = subprocess.run([sys.executable, "-O", "-c", _BROKEN], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert proc.stdout.count("refused:") == 3


# -------------------------------- issue 22, D12: one bounded reader for every input file
RUN_TWIN = ["run", "--machine", "twin", "--controller", "constant", "--u-V", "4.75", "1.0",
            "--duration-s", "0.1", "--no-scheduling"]


def _main_in_time(argv, fifo=None, timeout_s: float = 30.0):
    """``(hung, rc)`` of ``main(argv)`` in a thread; a call still blocked on ``fifo`` after
    ``timeout_s`` is released (the FIFO opened for writing and closed), so it ends either way."""
    import os
    import threading

    out: dict = {}
    t = threading.Thread(target=lambda: out.update(rc=main(argv)), daemon=True)
    t.start()
    t.join(timeout_s)
    hung = t.is_alive()
    if hung and fifo is not None:
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))  # the reader sees end of file
        t.join(30)
    return hung, out.get("rc")


def _argv(option: str, model) -> list[str]:
    """A quick command line that reads the file of ``option`` (its path to be appended)."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = str(sock.getsockname()[1])
    return {
        "--tare": [*RUN_TWIN, "--tare"],
        "--pid-gains": ["compare", "--model", str(model), "--controllers", "pid", "--json",
                        str(model.with_name("compare.json")), "--pid-gains"],
        "--plant": ["simulate", "--controller", "pid", "--duration-s", "0.1", "--plant"],
        "--reference": ["simulate", "--controller", "pid", "--duration-s", "0.1",
                        "--reference"],
        "--web-profile": ["serve-twin", "--insecure", "--lock-step", "--duration-s", "0.05",
                          "--port", port, "--web-profile"],
        "--model": [*OPEN_LOOP, "--duration-s", "0.1", "--model"],
    }[option]


@pytest.mark.parametrize("option", ["--tare", "--pid-gains", "--plant", "--web-profile"])
def test_a_fifo_as_an_input_file_is_refused_without_blocking(small_model_file, tmp_path, capsys,
                                                            option):
    import os

    suffix = {"--plant": ".toml", "--web-profile": ".csv"}.get(option, ".json")
    fifo = tmp_path / f"input{suffix}"
    os.mkfifo(fifo)
    hung, rc = _main_in_time([*_argv(option, small_model_file), str(fifo)], fifo=fifo)
    err = capsys.readouterr().err
    assert not hung, f"{option} FIFO: the command blocked on it"
    assert rc == 2 and option in err and "FIFO" in err and "regular file" in err, err


@pytest.mark.parametrize("option", ["--tare", "--pid-gains", "--plant", "--reference", "--model",
                                    "--web-profile"])
def test_a_device_as_an_input_file_is_refused_before_reading(small_model_file, tmp_path, capsys,
                                                            option):
    import os

    suffix = {"--plant": ".toml", "--reference": ".csv", "--web-profile": ".csv",
              "--model": ".npz"}.get(option, ".json")
    link = tmp_path / f"zero{suffix}"  # the suffix the option wants, /dev/zero behind it
    os.symlink("/dev/zero", link)
    hung, rc = _main_in_time([*_argv(option, small_model_file), str(link)])
    err = capsys.readouterr().err
    assert not hung
    assert rc == 2 and "character device" in err and "regular file" in err, err
    assert option in err, err


@pytest.mark.parametrize("option, suffix, cap", [
    ("--tare", ".json", "1 MiB"), ("--pid-gains", ".json", "1 MiB"),
    ("--plant", ".toml", "1 MiB"), ("--web-profile", ".csv", "16 MiB"),
    ("--model", ".npz", "64 MiB"),
])
def test_an_input_over_its_cap_is_refused_by_its_size_with_the_cap_stated(
        small_model_file, tmp_path, capsys, option, suffix, cap):
    big = tmp_path / f"big{suffix}"
    head = {".csv": b"time_s,web_speed_mm_per_s,web_tension_N\n0,0,20\n", ".toml": b"[plant]\n",
            ".npz": b"PK\x03\x04"}.get(suffix, b'{"format": "flexmpc-tare"}')
    limit = int(cap.split()[0]) << 20
    with open(big, "wb") as fh:  # sparse: the size is there, no disk taken
        fh.write(head)
        fh.truncate(limit + 1)
    rc = main([*_argv(option, small_model_file), str(big)])
    err = capsys.readouterr().err
    assert rc == 2 and option in err and cap in err, err


def test_lowered_caps_refuse_profiles_and_datasets(tmp_path, capsys, monkeypatch):
    import flexmpc._io as io_

    profile = _profile(tmp_path / "p.csv", [0.0, 0.1, 0.2], [12.0, 13.0, 12.0], [12.0] * 3)
    monkeypatch.setattr(io_, "MAX_PROFILE_BYTES", 40, raising=False)
    assert main([*OPEN_LOOP, "--duration-s", "0.1", "--reference", str(profile)]) == 2
    assert "at most 40 bytes" in capsys.readouterr().err
    data = tmp_path / "d.csv"
    data.write_text("time_s,u_inner_V,u_outer_V,force_inner_N,force_outer_N\n"
                    + "".join(f"{0.01 * k:.2f},4,1,12,12\n" for k in range(300)))
    monkeypatch.setattr(io_, "MAX_DATASET_BYTES", 1000, raising=False)
    assert main(["identify", "--data", str(data), "--out", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "--data" in err and "at most 1000 bytes" in err, err
