"""``flexmpc simulate`` open loop and its refusals (exit status 2, nothing written)."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd

from flexmpc.cli import main


def test_constant_open_loop_writes_json_and_parquet(tmp_path):
    js, log = tmp_path / "out.json", tmp_path / "out.parquet"
    rc = main(
        ["simulate", "--controller", "constant", "--u-V", "4.75", "1.0", "--duration-s", "5",
         "--json", str(js), "--log", str(log)]
    )
    assert rc == 0
    summary = json.loads(js.read_text())
    for k in range(2):
        assert 12.0 < summary["mean_force_N"][k] < 14.0
        assert 0.0 < summary["peak_to_peak_force_N"][k] < 1.0
    frame = pd.read_parquet(log)
    assert list(frame.columns[:5]) == [
        "time_s", "u_inner_V", "u_outer_V", "force_inner_N", "force_outer_N"
    ]
    assert len(frame) == 500
    assert (frame["u_inner_V"] == 4.75).all()


def test_bad_plant_file_exits_2_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "p.toml"
    bad.write_text("[plant]\nflexure_stiffness_N_per_mm = -3\n")
    js = tmp_path / "out.json"
    rc = main(["simulate", "--plant", str(bad), "--u-V", "4.75", "1.0", "--json", str(js)])
    assert rc == 2
    assert "flexure_stiffness_N_per_mm" in capsys.readouterr().err
    assert not js.exists()


def test_missing_voltage_and_bad_duration_exit_2(tmp_path, capsys):
    assert main(["simulate", "--controller", "constant"]) == 2
    assert "--u-V" in capsys.readouterr().err
    assert main(["simulate", "--u-V", "4", "1", "--duration-s", "-1"]) == 2
    assert main(["simulate", "--u-V", "4", "1", "--json", str(tmp_path / "x.txt")]) == 2


def test_console_script_help_and_usage_error():
    proc = subprocess.run(
        [sys.executable, "-m", "flexmpc.cli", "simulate", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and "--u-V" in proc.stdout
    proc = subprocess.run(
        [sys.executable, "-m", "flexmpc.cli", "simulate", "--no-such-option"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2


def test_a_model_of_another_sample_period_exits_2_naming_both(tmp_path, capsys,
                                                              small_model_file):
    path = small_model_file  # identified on the twin at 0.01 s
    plant = tmp_path / "p.toml"
    plant.write_text("[plant]\ncontrol_period_s = 0.005\n")
    rc = main(["simulate", "--model", str(path), "--controller", "adaptive", "--plant",
               str(plant), "--duration-s", "0.1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "0.01 s" in err and "0.005 s" in err


SIM = ["simulate", "--controller", "pid", "--reference", "step", "--duration-s", "1"]


def test_figure_writes_the_tracking_figure_with_its_error_panel(tmp_path, monkeypatch):
    import matplotlib.figure

    from flexmpc.report.figures import ERROR_YLABEL

    drawn = []
    real = matplotlib.figure.Figure.savefig

    def capture(fig, *args, **kwargs):
        drawn.append([(ax.get_ylabel(), ax) for ax in fig.axes])
        return real(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", capture)
    png, js = tmp_path / "run.png", tmp_path / "run.json"
    assert main([*SIM, "--figure", str(png), "--json", str(js)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and js.is_file()
    (axes,) = drawn
    labels = [label for label, _ in axes]
    assert labels.count("force (N)") == labels.count(ERROR_YLABEL) == 2
    force = [ax for label, ax in axes if label == "force (N)"]
    error = [ax for label, ax in axes if label == ERROR_YLABEL]
    assert all(f.get_shared_x_axes().joined(f, e) for f, e in zip(force, error, strict=True))
    # nothing else left in the directory (no temporary file)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json", "run.png"]


def test_figure_refuses_an_existing_file_or_a_missing_directory_before_the_run(tmp_path, capsys,
                                                                             monkeypatch):
    import flexmpc.sim

    def no_run(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(flexmpc.sim, "simulate_closed_loop", no_run)
    js = tmp_path / "out.json"
    users = tmp_path / "users.png"
    users.write_bytes(b"a user's figure")
    assert main([*SIM, "--figure", str(users), "--json", str(js)]) == 2
    err = capsys.readouterr().err
    assert "--figure" in err and "exists" in err and "not overwritten" in err
    assert users.read_bytes() == b"a user's figure"
    link = tmp_path / "link.png"
    link.symlink_to(tmp_path / "nowhere.png")  # a dangling link is not written through either
    assert main([*SIM, "--figure", str(link)]) == 2
    assert "exists" in capsys.readouterr().err and not (tmp_path / "nowhere.png").exists()
    missing = tmp_path / "no_such_dir" / "run.png"
    assert main([*SIM, "--figure", str(missing), "--json", str(js)]) == 2
    err = capsys.readouterr().err
    assert "--figure" in err and "does not exist" in err and "no_such_dir" in err
    assert not missing.parent.exists()
    (tmp_path / "a_dir.png").mkdir()
    assert main([*SIM, "--figure", str(tmp_path / "a_dir.png")]) == 2
    assert "directory" in capsys.readouterr().err
    assert main([*SIM, "--figure", str(tmp_path / "run.pdf")]) == 2
    assert "must end in .png" in capsys.readouterr().err
    assert not js.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir.png", "link.png", "users.png"]
