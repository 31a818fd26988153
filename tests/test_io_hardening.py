"""The one writer of ``flexmpc._io``: no planted file or link written through, modes by content,
nothing half-written, output directories guarded (issue 13, items 1, 7 and 8)."""

from __future__ import annotations

import contextlib
import json
import os
import stat

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc._io import (
    MARKER,
    atomic_open,
    atomic_path,
    check_distinct,
    ensure_dir,
    prepare_output_dir,
    write_bytes,
    write_json,
)
from flexmpc.errors import InputError
from tests.conftest import examples

UMASKS = st.sampled_from([0o000, 0o002, 0o007, 0o022, 0o027, 0o077])
_FAST = settings(max_examples=examples(12), deadline=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture])


@contextlib.contextmanager
def umask(mask: int):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def expected_mode(mask: int) -> int:
    return 0o666 & ~mask & ~0o002


@_FAST
@given(mask=UMASKS, planted=st.sampled_from(["file", "symlink"]), name=st.sampled_from(
    ["server", "client", "a-b_c"]))
def test_certs_never_write_the_key_through_a_planted_file_or_link(tmp_path_factory, mask,
                                                                  planted, name):
    from flexmpc.runtime.security import make_self_signed

    d = tmp_path_factory.mktemp("pki")
    os.chmod(d, 0o700)
    victim = tmp_path_factory.mktemp("elsewhere") / "victim.txt"
    victim.write_bytes(b"do not touch")
    plants = []
    for target in (f"{name}_key.pem", f"{name}_cert.der"):
        for tmp_name in (f".{target}.tmp", f".{target}.tmp.pem", f".{target}.pem"):
            p = d / tmp_name
            if planted == "file":
                p.write_bytes(b"planted")
                os.chmod(p, 0o644)
            else:
                p.symlink_to(victim)
            plants.append(p)
    with umask(mask):
        cert, key = make_self_signed(d, name)
    assert mode(key) == 0o600, oct(mode(key))
    assert stat.S_ISREG(os.lstat(key).st_mode) and stat.S_ISREG(os.lstat(cert).st_mode)
    assert mode(d) == 0o700
    assert victim.read_bytes() == b"do not touch"
    assert key.read_bytes().startswith(b"-----BEGIN RSA PRIVATE KEY-----")
    for p in plants:  # the planted names were neither used nor followed
        assert os.path.lexists(p)
        if planted == "file":
            assert p.read_bytes() == b"planted"


@_FAST
@given(mask=UMASKS)
def test_modes_follow_the_content_not_only_the_umask(tmp_path_factory, mask):
    """Secrets 0600 in 0700 directories; other files 0666 less the umask, never o+w."""
    from flexmpc.runtime.security import make_self_signed

    root = tmp_path_factory.mktemp("modes")
    with umask(mask):
        write_json(root / "out" / "r.json", {"a": 1})
        write_bytes(root / "out" / "r.bin", b"x")
        ensure_dir(root / "made")
        cert, key = make_self_signed(root / "pki", "server")
    for f in (root / "out" / "r.json", root / "out" / "r.bin", cert):
        assert mode(f) == expected_mode(mask), (f.name, oct(mode(f)), oct(mask))
    assert mode(key) == 0o600
    assert mode(root / "pki") == 0o700
    for dd in (root / "out", root / "made"):
        assert mode(dd) == 0o777 & ~mask & ~0o002, (dd.name, oct(mode(dd)))


def test_model_trace_and_run_log_modes_under_umask_000(tmp_path, small_model_file):
    """Under umask 000 nothing is world-writable and a report can still be read by others."""
    from flexmpc.cli import main
    from flexmpc.runtime.runlog import RUN_LOG_COLUMNS, RunLogWriter

    with umask(0o000):
        rc = main(["simulate", "--controller", "constant", "--u-V", "4.75", "1.0",
                   "--duration-s", "0.2", "--json", str(tmp_path / "s.json"),
                   "--log", str(tmp_path / "s.parquet")])
        assert rc == 0
        log = RunLogWriter(tmp_path / "logs" / "run.parquet")
        row = tuple("" if t == "string" else (False if t == "bool" else 0.0)
                    for t in (str(c[1]) for c in RUN_LOG_COLUMNS))
        log.append(row)
        log.close()
        from flexmpc.ident import NarxNet

        NarxNet.load(small_model_file).save(tmp_path / "copy.npz")
    for f in ("s.json", "s.parquet", "copy.npz", "logs/run.parquet"):
        assert mode(tmp_path / f) == 0o664, (f, oct(mode(tmp_path / f)))
    assert mode(tmp_path / "logs") == 0o775


@settings(max_examples=examples(30), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(old=st.binary(max_size=64), new=st.binary(max_size=64), fail_after=st.integers(0, 64))
def test_a_failed_write_leaves_the_target_as_it_was(tmp_path_factory, old, new, fail_after):
    d = tmp_path_factory.mktemp("atomic")
    target = d / "t.bin"
    target.write_bytes(old)
    with pytest.raises(RuntimeError), atomic_open(target, "wb") as fh:
        fh.write(new[:fail_after])
        raise RuntimeError("interrupted")
    assert target.read_bytes() == old
    assert sorted(p.name for p in d.iterdir()) == ["t.bin"]


def test_a_link_at_the_target_is_replaced_not_followed(tmp_path):
    victim = tmp_path / "victim.json"
    victim.write_text("{}")
    link = tmp_path / "out.json"
    link.symlink_to(victim)
    write_json(link, {"x": 1})
    assert victim.read_text() == "{}"
    assert not link.is_symlink() and json.loads(link.read_text()) == {"x": 1}


def test_an_exclusive_write_never_replaces_a_file_that_appeared_meanwhile(tmp_path):
    """``exclusive`` (``simulate --figure``): the target is linked, not renamed, onto: a file
    or a link that appears at it while the content is written is left as it was."""
    target = tmp_path / "fig.png"
    with atomic_path(target, exclusive=True) as tmp:
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new" and stat.S_IMODE(target.stat().st_mode) & 0o002 == 0
    victim = tmp_path / "victim.png"
    victim.write_bytes(b"user's")
    for planted in ("file", "link"):
        target = tmp_path / f"{planted}.png"
        with pytest.raises(InputError, match="exists; it is not overwritten"):
            with atomic_path(target, exclusive=True) as tmp:
                tmp.write_bytes(b"new")
                if planted == "file":
                    target.write_bytes(b"user's")
                else:
                    target.symlink_to(victim)
        assert target.read_bytes() == b"user's" and victim.read_bytes() == b"user's"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fig.png", "file.png", "link.png", "victim.png"]


def test_output_directories_are_guarded(tmp_path):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "README.md").write_text("my notes")
    with pytest.raises(InputError, match="did not make"):
        prepare_output_dir(user, "--out")
    assert (user / "README.md").read_text() == "my notes" and not (user / MARKER).exists()
    prepare_output_dir(user, "--out", force=True)
    made = tmp_path / "new" / "out"
    prepare_output_dir(made, "--out")
    (made / "a.txt").write_text("x")
    prepare_output_dir(made, "--out")  # made by flexmpc: may be written again
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="not a directory"):
        prepare_output_dir(tmp_path / "file", "--out")


def test_an_output_naming_an_input_is_refused(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("a")
    with pytest.raises(InputError, match="--log .* is the file given as --reference"):
        check_distinct({"--reference": p}, {"--log": tmp_path / "." / "x.csv"})
    with pytest.raises(InputError, match="name the same file"):
        check_distinct({}, {"--json": tmp_path / "a.json", "--log": tmp_path / "a.json"})
    check_distinct({"--reference": p}, {"--log": tmp_path / "y.csv", "--json": None})


def test_export_c_never_overwrites_a_users_readme(tmp_path, small_model_file):
    from flexmpc.cli import main

    out = tmp_path / "c"
    out.mkdir()
    (out / "README.md").write_text("my own readme")
    assert main(["export-c", "--model", str(small_model_file), "--out", str(out)]) == 2
    assert (out / "README.md").read_text() == "my own readme"
    assert sorted(p.name for p in out.iterdir()) == ["README.md"]
    fresh = tmp_path / "fresh"
    assert main(["export-c", "--model", str(small_model_file), "--out", str(fresh)]) == 0
    assert main(["export-c", "--model", str(small_model_file), "--out", str(fresh)]) == 0
    assert (fresh / "flexmpc_step.c").is_file()


def test_simulate_log_onto_its_profile_is_refused(tmp_path, capsys):
    from flexmpc.cli import main

    prof = tmp_path / "prof.csv"
    text = "time_s,ref_inner_N,ref_outer_N\n0,12,12\n1,13,13\n"
    prof.write_text(text)
    rc = main(["simulate", "--controller", "constant", "--u-V", "4.75", "1.0",
               "--reference", str(prof), "--log", str(prof)])
    assert rc == 2 and "--reference" in capsys.readouterr().err
    assert prof.read_text() == text


def test_identify_save_data_onto_its_data_is_refused(tmp_path, capsys):
    from flexmpc.cli import main
    from flexmpc.ident import excitation_data
    from flexmpc.plant import FlexurePrinterTwin

    rec = excitation_data(FlexurePrinterTwin(seed=0), n_samples=400, seed=0)
    frame = rec.to_frame()
    frame["operator_note"] = "kept"
    x = tmp_path / "x.csv"
    frame.to_csv(x, index=False)
    before = x.read_bytes()
    rc = main(["identify", "--data", str(x), "--save-data", str(x), "--out",
               str(tmp_path / "m.npz"), "--max-iter", "1", "--restarts", "1", "--no-progress"])
    assert rc == 2 and "--data" in capsys.readouterr().err
    assert x.read_bytes() == before
    assert not (tmp_path / "m.npz").exists()


def test_unwritable_output_directory_is_refused_before_the_run(tmp_path, capsys):
    from flexmpc.cli import main

    if os.geteuid() == 0:
        pytest.skip("root writes into any directory")
    locked = tmp_path / "locked"
    locked.mkdir()
    os.chmod(locked, 0o500)
    try:
        rc = main(["simulate", "--controller", "constant", "--u-V", "4.75", "1.0",
                   "--duration-s", "100", "--json", str(locked / "s.json")])
    finally:
        os.chmod(locked, 0o700)
    assert rc == 2 and "not writable" in capsys.readouterr().err


def test_unwritable_output_path_below_a_file_is_refused_before_the_run(tmp_path, capsys):
    from flexmpc.cli import main

    (tmp_path / "afile").write_text("")
    rc = main(["simulate", "--controller", "constant", "--u-V", "4.75", "1.0",
               "--duration-s", "3000", "--json", str(tmp_path / "afile" / "s.json")])
    assert rc == 2 and "not a directory" in capsys.readouterr().err


# ------------------------------------------ issue 22, D10: the run log's parts through _io
def _lock_step_run(log, seconds: float):
    from flexmpc.control import ConstantController
    from flexmpc.plant import FlexurePrinterTwin
    from flexmpc.runtime import Runner, SimulatedClock, SimulatedMachine, Supervisor
    from flexmpc.sim import ConstantReference

    twin = FlexurePrinterTwin(seed=0)
    sup = Supervisor(ConstantController([4.75, 1.0]), twin.input_limits_V, 0.01)
    return Runner(SimulatedMachine(twin, seed=0), sup, ConstantReference(12.0),
                  clock=SimulatedClock(), log=log).run(seconds)


def test_a_link_planted_at_a_later_log_part_is_never_written_through(tmp_path):
    from flexmpc.runtime.runlog import RunLogWriter

    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"do not touch")
    path = tmp_path / "logs" / "run.parquet"
    log = RunLogWriter(path, rows_per_file=50, batch_rows=10)
    link = path.with_name("run.1.arrows")
    os.symlink(victim, link)  # planted after the log started, where part 1 will be
    res = _lock_step_run(log, 1.0)
    n = res.summary["periods"]
    assert n >= 100 and not res.summary["aborted"]  # the run went on
    with pytest.raises(OSError, match="run.1.arrows"):
        log.close()
    assert victim.read_bytes() == b"do not touch"
    assert link.is_symlink() and (tmp_path / "logs" / "run.parquet").is_file()  # part 0 is there
    assert log.written_rows == 50 and log.dropped_rows == n - 50
    assert log.failed_at_s == pytest.approx(0.5)


def test_the_live_log_stream_has_the_mode_of_every_output(tmp_path):
    import time

    from flexmpc.runtime.runlog import RUN_LOG_COLUMNS, RunLogWriter

    row = tuple("" if t == "string" else (False if t == "bool" else 0.0)
                for t in (str(c[1]) for c in RUN_LOG_COLUMNS))
    with umask(0o000):
        log = RunLogWriter(tmp_path / "run.parquet", flush_s=0.05)
        log.append(row)
        stream = tmp_path / "run.0.arrows"
        t_end = time.monotonic() + 30
        while not (stream.exists() and stream.stat().st_size > 0) and time.monotonic() < t_end:
            time.sleep(0.01)
        live = mode(stream)
        log.close()
    assert live == expected_mode(0o000) == 0o664, oct(live)
    assert mode(tmp_path / "run.parquet") == 0o664
