"""A property test of the whole command line (issue 13): hostile and careless values for every
option of every command, and broken TOML, CSV, Parquet, npz, certificate and JSON files.

For every generated command line the command
- exits 0, or 2 with a message, or 1 with a documented runtime failure ("... failed", or a run
  that ended in a fault state and printed its summary), never with a traceback;
- finishes: its duration-like options are bounded by the parser, and the runs themselves are
  shortened here (the real code path, a shorter simulated or wall time) so that an example takes
  seconds; whole jobs (``demo``, ``reproduce`` without ``--from-results``, ``bench``) stop at the
  point where their work would begin, after every check of their options;
- leaves every file that existed before byte-identical except the command's declared outputs,
  and leaves no temporary file behind.

Input files are also a FIFO, a device (``/dev/zero`` behind the right suffix), a file over its
cap (the caps of :mod:`flexmpc._io` are lowered here, so that a file of a few hundred kB is over
them) and a path too long for the file system; outputs a path too long.  A FIFO must be refused
without blocking, the others with exit status 2 (issue 22).

The examples per command default to a small number for CI (ten times as many in the "thorough"
hypothesis profile); ``FLEXMPC_CLI_EXAMPLES=500`` runs a longer search.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import io
import os
import re
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
import typer
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc.cli import app, main
from tests.conftest import examples

EXAMPLES = int(os.environ.get("FLEXMPC_CLI_EXAMPLES", str(examples(6))))

FLOAT_OPTS = {"--u-V", "--level-N", "--duration-s", "--settle-s", "--rmse-from-s",
              "--max-rate-V-per-s",
              "--timeout-s", "--test-fraction", "--inner-range-V", "--outer-range-V",
              "--retract-V", "--force-range-N", "--max-split-N", "--handover-N", "--average-s",
              "--max-std-N", "--setpoint-range-N", "--hold-s", "--max-rmse-N",
              "--sensor-filter-s", "--max-overshoot-pct", "--chain-filter-s"}
INT_OPTS = {"--seed", "--preview-steps", "--samples", "--horizon-steps", "--hidden", "--restarts", "--max-iter",
            "--port", "--watchdog-periods", "--extra-delay-periods", "--days", "--workers", "--cpu",
            "--lags", "--max-evaluations", "--delay-margin-periods"}
TEXT_OPTS = {"--controller", "--fallback", "--training", "--host", "--user", "--name",
             "--controllers", "--scheduler", "--reference", "--machine", "--hmi", "--seeds",
             "--references", "--delay-margin-controllers"}
IN_FILES = {"--model": ".npz", "--plant": ".toml", "--config": ".toml", "--data": ".csv",
            "--cert": ".der", "--key": ".pem", "--server-cert": ".der", "--trust": ".der",
            "--password-file": ".txt", "--from-results": ".json", "--tare": ".json",
            "--web-profile": ".csv", "--hmi-cert": ".der", "--hmi-key": ".pem",
            "--pid-gains": ".json"}
OUT_FILES = {"--json": ".json", "--log": ".parquet", "--figure": ".png", "--save-data": ".csv"}
#: Input options read by :func:`flexmpc._io.read_bounded` (offered FIFOs and devices; the
#: certificate, key and password files have their own reader).
BOUNDED_FILES = {"--model", "--plant", "--config", "--data", "--tare", "--web-profile",
                 "--pid-gains", "--from-results"}
#: The caps of :mod:`flexmpc._io` while the property runs: above every file of the workspace,
#: below :data:`OVERSIZE`.
LOWERED_CAPS = {"MAX_JSON_BYTES": 16 << 10, "MAX_TOML_BYTES": 16 << 10,
                "MAX_NPZ_BYTES": 256 << 10, "MAX_NPZ_MEMBER_BYTES": 256 << 10,
                "MAX_WEB_PROFILE_BYTES": 16 << 10, "MAX_PROFILE_BYTES": 16 << 10,
                "MAX_DATASET_BYTES": 256 << 10, "MAX_RESULTS_BYTES": 16 << 10}
#: Size of an oversize input file, bytes.
OVERSIZE = 300 << 10
DIR_OUT_COMMANDS = {"certs", "export-c", "reproduce", "demo"}

#: The base command line of each command: valid and quick; the generated options replace these.
BASE = {
    "simulate": ["--controller", "constant", "--u-V", "4.75", "1.0", "--duration-s", "0.2"],
    "run": ["--machine", "twin", "--controller", "constant", "--u-V", "4.75", "1.0",
            "--duration-s", "0.1", "--rmse-from-s", "0"],
    "serve-twin": ["--insecure", "--lock-step", "--duration-s", "0.05", "--port", "{port}"],
    "identify": ["--samples", "600", "--max-iter", "1", "--restarts", "1", "--no-progress",
                 "--out", "{ws}/id_out.npz"],
    "certs": ["--out", "{ws}/pki_new"],
    "export-c": ["--model", "{ws}/good.npz", "--out", "{ws}/c_out"],
    "compare": ["--model", "{ws}/good.npz", "--json", "{ws}/cmp.json", "--controllers", "pid"],
    "reproduce": ["--out", "{ws}/repro", "--from-results", "{ws}/broken.json", "--workers", "1"],
    "bench": ["--quick"],
    "demo": ["--out", "{ws}/demo", "--quick"],
    "export-onnx": ["--model", "{ws}/good.npz", "--out", "{ws}/m.onnx"],
    "tare": ["--machine", "opc.tcp://127.0.0.1:9", "--insecure", "--timeout-s", "0.2",
             "--out", "{ws}/tare.json"],
    "hmi": ["--twin", "--model", "{ws}/good.npz", "--duration-s", "0.1", "--port", "0"],
    "tune-pid": ["--json", "{ws}/gains.json", "--controllers", "pid", "--seeds", "0",
                 "--references", "step", "--duration-s", "0.1", "--max-evaluations", "1"],
}
#: The files of the workspace that every example finds there.
INPUTS = ("good.npz", "good.toml", "profile.csv", "password.txt", "broken.json",
          "pki/server_cert.der", "pki/server_key.pem")
#: Suffix of ``--out`` where it is a file.
OUT_SUFFIX = {"identify": ".npz", "export-onnx": ".onnx", "tare": ".json"}


class _WorkStarts(Exception):
    """Raised where a whole job's work would begin: every check of its options has passed."""


@functools.cache
def _options():
    cmd = typer.main.get_command(app)
    return {name: {p.opts[0]: p for p in c.params} for name, c in cmd.commands.items()}


# built once at import, outside any strategy: building the commands may import rich, which
# draws from the random module at import (hypothesis refuses strategies that touch it)
_options()


def test_every_option_of_every_command_is_covered():
    for name, opts in _options().items():
        assert name in BASE, name
        for opt, p in opts.items():
            known = (opt in FLOAT_OPTS | INT_OPTS | TEXT_OPTS or opt in IN_FILES
                     or opt in OUT_FILES or opt == "--out" or getattr(p, "is_flag", False))
            assert known, f"{name} {opt} is not classified for the property test"


# ------------------------------------------------------------------------------ strategies
_odd_text = st.sampled_from(
    ["", " ", "nan", "-nan", "inf", "-inf", "1e309", "-1e309", "1e-320", "0x1f", "1_000",
     "١٢", "--", "-0", "0", "-1", "4294967296", "18446744073709551617", "1e3", "3.5",
     "\x00", "é", "../../etc/passwd", "opc.tcp://[::1", "twin", "constant", "adaptive", "pid",
     "step", "none", "a" * 300]
)
_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e3, 1e3).map(lambda v: f"{v:.6g}"),
    st.integers(-2**70, 2**70).map(str),
    st.integers(-5, 100).map(str),
    _odd_text,
    st.text(max_size=6),
)
_texts = st.one_of(_odd_text, st.text(max_size=12),
                   st.sampled_from(["adaptive", "nnmpc-gn", "pid", "constant", "robust",
                                    "one_step", "multi_step", "127.0.0.1", "localhost",
                                    "bad host", "opc.tcp://127.0.0.1:9", "step", "ramp",
                                    "sine", "pid,adaptive", "tcp://127.0.0.1:9"]))

_PLANT_KEYS = ["flexure_stiffness_N_per_mm", "command_min_V", "command_max_V", "disturbances",
               "control_period_s", "loadcell_resolution_N", "nonsense_key"]
_toml_value = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda v: "nan" if v != v else ("inf" if v == float("inf") else
                                        ("-inf" if v == float("-inf") else repr(v)))),
    st.integers(-2**65, 2**65).map(str), st.sampled_from(["true", '"x"', "[1, 2]", "[1, 2, 3]",
                                                        "[[0, 7], [-3, 4]]", "{a = 1}", "[]"]),
)


@st.composite
def _broken_file(draw, suffix: str) -> bytes:
    kind = draw(st.sampled_from(["random", "empty", "structured", "truncated"]))
    if kind == "random":
        return draw(st.binary(max_size=2048))
    if kind == "empty":
        return b""
    if suffix == ".toml":
        table = draw(st.sampled_from(["plant", "controller", "other"]))
        keys = draw(st.lists(st.sampled_from(_PLANT_KEYS + ["iterations", "bias_gain",
                                                            "input_limits_V", "solver",
                                                            "prediction_horizon_steps"]),
                             max_size=3, unique=True))
        body = "".join(f"{k} = {draw(_toml_value)}\n" for k in keys)
        text = f"[{table}]\n{body}"
        return text.encode() if kind == "structured" else text.encode()[: draw(st.integers(0, 20))]
    if suffix in (".csv", ".parquet"):
        n = draw(st.integers(0, 12))
        header = draw(st.sampled_from(["time_s,ref_inner_N,ref_outer_N",
                                       "time_s,u_inner_V,u_outer_V,force_inner_N,force_outer_N",
                                       "a,b", ""]))
        cols = max(1, header.count(",") + 1)
        rows = [",".join(draw(_numbers.filter(lambda s: "," not in s and "\n" not in s))
                         for _ in range(cols)) for _ in range(n)]
        return ("\n".join([header, *rows]) + "\n").encode("utf-8", "surrogatepass")
    if suffix == ".npz":
        buf = io.BytesIO()
        arrays = {draw(st.sampled_from(["w1", "b1", "metadata", "lags", "x"])):
                  np.asarray(draw(st.lists(st.floats(allow_nan=True), max_size=4)))}
        np.savez(buf, **arrays)
        data = buf.getvalue()
        return data if kind == "structured" else data[: draw(st.integers(0, len(data)))]
    if suffix == ".json":
        return draw(st.sampled_from([b"{}", b"[]", b'{"meta": 1}', b"nul", b'{"a": NaN}']))
    return draw(st.binary(max_size=256))


@st.composite
def _command_line(draw, command: str, ws: Path, port: int):
    opts = _options()[command]
    argv = [a.format(ws=ws, port=port) for a in BASE[command]]
    chosen = draw(st.lists(st.sampled_from(sorted(opts)), min_size=1, max_size=3, unique=True))
    declared: list[Path] = []
    for opt in chosen:
        p = opts[opt]
        nargs = p.nargs if p.nargs > 0 else 1
        if getattr(p, "is_flag", False):
            argv.append(opt)
            continue
        if opt in FLOAT_OPTS or opt in INT_OPTS:
            values = [draw(_numbers) for _ in range(nargs)]
        elif opt in TEXT_OPTS:
            values = [draw(_texts)]
            if opt == "--reference" and draw(st.booleans()):
                values = [str(_write(ws, draw(_broken_file(".csv")), ".csv"))]
        elif opt in IN_FILES:
            suffix = IN_FILES[opt]
            if opt == "--data":
                suffix = draw(st.sampled_from([".csv", ".parquet"]))
            choices = ["broken", "missing", "directory", "good", "other", "long", "oversize"]
            choice = draw(st.sampled_from(
                choices + (["fifo", "device"] if opt in BOUNDED_FILES else [])))
            if choice == "fifo":
                path = ws / "fifo" / f"in{suffix}"
            elif choice == "device":
                path = ws / "dev" / f"zero{suffix}"
            elif choice == "long":
                path = _long_path(ws, suffix, draw(st.booleans()))
            elif choice == "oversize":
                path = _write(ws, _oversize(suffix), suffix)
            elif choice == "broken":
                path = _write(ws, draw(_broken_file(suffix)), suffix)
            elif choice == "missing":
                path = ws / f"missing{suffix}"
            elif choice == "directory":
                path = ws / "a_dir"
            elif choice == "good":
                path = {".npz": ws / "good.npz", ".toml": ws / "good.toml",
                        ".der": ws / "pki" / "server_cert.der",
                        ".pem": ws / "pki" / "server_key.pem", ".csv": ws / "profile.csv",
                        ".parquet": ws / "profile.csv", ".txt": ws / "password.txt",
                        ".json": ws / "broken.json"}[suffix]
            else:  # another input of the workspace (a fixed list: outputs come and go)
                path = ws / draw(st.sampled_from(INPUTS))
            values = [str(path)]
        else:  # an output file or directory
            suffix = OUT_FILES.get(opt, OUT_SUFFIX.get(command, ".npz"))
            is_dir = opt == "--out" and command in DIR_OUT_COMMANDS
            choice = draw(st.sampled_from(["new", "input", "wrong-suffix", "directory",
                                           "under-a-file", "nested", "long"]))
            if choice == "long":
                path = _long_path(ws, "" if is_dir else suffix, draw(st.booleans()))
            elif choice == "new":
                path = ws / f"out_{draw(st.integers(0, 99))}{'' if is_dir else suffix}"
            elif choice == "input":
                path = draw(st.sampled_from([ws / "good.npz", ws / "profile.csv", ws / "good.toml",
                                             ws / "user_dir"]))
            elif choice == "wrong-suffix":
                path = ws / "out.txt"
            elif choice == "directory":
                path = ws / "user_dir"
            elif choice == "under-a-file":
                path = ws / "profile.csv" / f"x{suffix}"
            else:
                path = ws / "nested" / "deeper" / f"x{'' if is_dir else suffix}"
            values = [str(path)]
            declared.append(path)
        argv += [opt, *values]
    return argv, declared


def _long_path(ws: Path, suffix: str, one_name: bool) -> Path:
    """A path the file system cannot take: one name of 300 bytes, or 5000 bytes in all."""
    if one_name:
        return ws / ("n" * 300 + suffix)
    return ws.joinpath(*["d" * 200] * 25) / f"x{suffix}"


def _oversize(suffix: str) -> bytes:
    """:data:`OVERSIZE` bytes that start as a file of ``suffix`` would."""
    head = {".csv": b"time_s,ref_inner_N,ref_outer_N\n0,12,12\n", ".toml": b"[plant]\n",
            ".json": b'{"format": "flexmpc-tare", "kind": "flexmpc-pid-gains"}',
            ".npz": b"PK\x03\x04"}.get(suffix, b"")
    return head + b" " * (OVERSIZE - len(head))


def _write(ws: Path, data: bytes, suffix: str) -> Path:
    d = ws / "gen"
    d.mkdir(exist_ok=True)
    path = d / f"{hashlib.sha256(data).hexdigest()[:12]}{suffix}"
    if suffix == ".parquet":
        try:
            import pandas as pd

            pd.read_csv(io.BytesIO(data)).to_parquet(path, index=False)
            return path
        except Exception:  # noqa: BLE001 - then the bytes themselves are the broken file
            pass
    path.write_bytes(data)
    return path


def _snapshot(root: Path) -> dict[Path, str]:
    out = {}
    for p in root.rglob("*"):
        if p.is_file() and not p.is_symlink():
            out[p] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# ------------------------------------------------------------------------------- workspace
@pytest.fixture(scope="module")
def workspace(tmp_path_factory, small_model_file):
    from flexmpc.runtime.security import make_self_signed

    ws = tmp_path_factory.mktemp("cli_ws")
    shutil.copyfile(small_model_file, ws / "good.npz")
    (ws / "good.toml").write_text("[plant]\nflexure_stiffness_N_per_mm = 20.0\n")
    (ws / "profile.csv").write_text("time_s,ref_inner_N,ref_outer_N\n0,12,12\n0.1,13,13\n")
    (ws / "password.txt").write_text("correct horse\n")
    (ws / "broken.json").write_text("{}")
    (ws / "a_dir").mkdir()
    (ws / "user_dir").mkdir()
    (ws / "user_dir" / "README.md").write_text("the user's own notes")
    make_self_signed(ws / "pki", "server")
    (ws / "fifo").mkdir()
    (ws / "dev").mkdir()
    for suffix in sorted(set(IN_FILES.values()) | {".parquet"}):
        os.mkfifo(ws / "fifo" / f"in{suffix}")
        os.symlink("/dev/zero", ws / "dev" / f"zero{suffix}")
    return ws


@pytest.fixture
def bounded(monkeypatch):
    """Shorten the runs (same code path, less time) and stop whole jobs where work begins."""
    import flexmpc.bench
    import flexmpc.cli.reproduce
    import flexmpc.demo
    import flexmpc.ident
    import flexmpc.ident.comparison
    import flexmpc.ident.identify
    import flexmpc.runtime.opcua_server
    import flexmpc.runtime.session
    import flexmpc.sim
    import flexmpc.sim.compare
    import flexmpc.tuning.pid_tuner

    real_sim = flexmpc.sim.simulate_closed_loop

    def short_sim(plant, ctrl, ref, duration_s=None, **kw):
        kw["settle_s"] = min(kw.get("settle_s", 0.0), 0.05)
        return real_sim(plant, ctrl, ref, 0.2, **kw)

    real_session = flexmpc.runtime.session.run_session

    def short_session(*a, **kw):
        kw["duration_s"] = 0.1
        kw["handle_signals"] = False
        return real_session(*a, **kw)

    real_serve = flexmpc.runtime.opcua_server.serve_twin
    real_identify = flexmpc.ident.identify_on_data
    real_excitation = flexmpc.ident.identify.excitation_data
    real_compare = flexmpc.sim.compare.compare_controllers

    def short_identify(data, *, config=None, **kw):
        if config is not None:
            config = dataclasses.replace(config, max_iter=min(config.max_iter, 2), restarts=1,
                                         hidden=min(config.hidden, 7))
        return real_identify(data, config=config, **kw)

    def stop(*a, **kw):
        raise _WorkStarts

    monkeypatch.setattr(flexmpc.sim, "simulate_closed_loop", short_sim)
    monkeypatch.setattr(flexmpc.runtime.session, "run_session", short_session)
    monkeypatch.setattr(flexmpc.runtime.opcua_server, "serve_twin",
                        lambda server, duration_s=None, announce=None: real_serve(server, 0.05,
                                                                                   announce))
    monkeypatch.setattr(flexmpc.ident, "identify_on_data", short_identify)
    monkeypatch.setattr(flexmpc.ident.identify, "excitation_data",
                        lambda plant, *, n_samples=600, **kw: real_excitation(
                            plant, n_samples=min(n_samples, 600), **kw))
    monkeypatch.setattr(flexmpc.sim.compare, "compare_controllers",
                        lambda net, **kw: real_compare(net, **{**kw, "controllers":
                                                               tuple(kw["controllers"])[:1],
                                                               "references": ("step",)}))
    monkeypatch.setattr(flexmpc.ident.comparison, "compare_models", stop, raising=False)
    monkeypatch.setattr(flexmpc.bench, "run_bench", stop)
    monkeypatch.setattr(flexmpc.demo, "run_demo", stop)
    monkeypatch.setattr(flexmpc.cli.reproduce, "_run_with_progress", stop)
    monkeypatch.setattr(flexmpc.tuning.pid_tuner, "tune_pid_gains", stop)
    import flexmpc._io

    for name, value in LOWERED_CAPS.items():
        monkeypatch.setattr(flexmpc._io, name, value, raising=False)


_TEMP = re.compile(r"^\..+\.[0-9a-f]{12}(\.[A-Za-z0-9]+)?$")


def _check_one(argv: list[str], ws: Path) -> None:
    declared = [Path(argv[i + 1]) for i, a in enumerate(argv[:-1])
                if a in OUT_FILES or a == "--out"]
    before = _snapshot(ws)
    out, err = io.StringIO(), io.StringIO()
    released: list[str] = []

    def release_fifos() -> None:
        """A command blocked on a FIFO: give it an end of file (and fail the example)."""
        for fifo in (ws / "fifo").iterdir():
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
                released.append(fifo.name)
            except OSError:  # no reader on this one
                pass

    timer = threading.Timer(120.0, release_fifos)
    timer.start()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except _WorkStarts:
            rc = 0
        finally:
            timer.cancel()
    assert not released, (argv, f"blocked on the FIFO {released}")
    e, o = err.getvalue(), out.getvalue()
    assert rc in (0, 1, 2), (argv, rc, e)
    if rc == 2:
        assert "error" in e.lower() or "invalid" in e.lower() or "usage" in e.lower(), (argv, e)
        assert "Traceback" not in e, (argv, e)
    if rc == 1:
        assert "failed" in e or "final state" in o, (argv, e, o)
    after = _snapshot(ws)

    def declared_output(p: Path) -> bool:
        return any(p == d or d in p.parents for d in declared) or p.parent.name == "gen"

    for p, digest in before.items():
        if declared_output(p) and rc in (0, 1):
            continue
        assert after.get(p) == digest, (argv, rc, e, f"{p} changed or vanished")
    if rc == 2:  # a refused command writes nothing
        new = [p for p in after if p not in before and p.parent.name != "gen"]
        assert not new, (argv, e, new)
    leftovers = [p for p in after if _TEMP.match(p.name)]
    assert not leftovers, (argv, leftovers)


@pytest.mark.parametrize("command", sorted(BASE))
def test_no_command_line_gives_a_traceback_or_touches_other_files(command, workspace, bounded,
                                                                   monkeypatch):
    import socket

    monkeypatch.chdir(workspace)
    monkeypatch.setenv("FLEXMPC_OPCUA_PASSWORD", "correct horse")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    @settings(max_examples=EXAMPLES, deadline=None,
              suppress_health_check=list(HealthCheck))
    @given(case=_command_line(command, workspace, port))
    def check(case):
        argv, _declared = case
        _check_one([command, *argv], workspace)

    check()


@pytest.mark.parametrize("command", sorted(BASE))
def test_every_file_option_refuses_a_path_too_long_with_exit_2(command, workspace, bounded,
                                                               monkeypatch, capsys):
    """A 5000-character path (and a 300-byte name) on every file option of every command: exit
    2 and the option named, never an ``Errno 36`` traceback, whether or not the command would
    have opened the file (issue 22, D17)."""
    monkeypatch.chdir(workspace)
    opts = _options()[command]
    files = sorted(o for o in opts if (o in IN_FILES or o in OUT_FILES or o == "--out")
                   and (command, o) != ("reproduce", "--plant"))  # a variant name, not a file
    assert files, command
    for opt in files:
        suffix = IN_FILES.get(opt) or OUT_FILES.get(opt) or OUT_SUFFIX.get(command, "")
        for one_name in (False, True):
            path = _long_path(workspace, suffix, one_name)
            argv = [command, *[a.format(ws=workspace, port=9) for a in BASE[command]], opt,
                    str(path)]
            rc = main(argv)
            err = capsys.readouterr().err
            assert rc == 2 and opt in err and "Traceback" not in err, (opt, one_name, rc, err)
            assert "at most 4096" in err or "at most 255" in err, (opt, err)
