"""``SimResult`` as the ecosystem expects it: a DataFrame with units in the names, a figure."""

from __future__ import annotations

import numpy as np
import pytest

import flexmpc
from flexmpc.errors import InputError


@pytest.fixture(scope="module")
def run():
    twin = flexmpc.FlexurePrinterTwin(seed=0)
    pid = flexmpc.make_controller("pid", input_limits_V=twin.input_limits_V)
    return flexmpc.simulate_closed_loop(twin, pid, flexmpc.StepReference(hold_s=0.5), seed=0)


def test_to_pandas_has_units_in_the_names_and_the_run_s_values(run):
    df = run.to_pandas()
    assert df.equals(run.to_frame())
    assert len(df) == run.time_s.size == 250
    numeric = [c for c in df.columns if c not in ("cost", "status")]
    assert all(c.endswith(("_s", "_V", "_N", "_us")) for c in numeric), numeric
    assert np.array_equal(df[["force_inner_N", "force_outer_N"]].to_numpy(), run.y_N)
    assert np.array_equal(df[["u_inner_V", "u_outer_V"]].to_numpy(), run.u_V)
    assert np.array_equal(df[["ref_inner_N", "ref_outer_N"]].to_numpy(), run.reference_N)
    assert list(df.columns[:5]) == list(flexmpc.sim.TRACE_COLUMNS)


def test_plot_draws_forces_reference_error_and_commands(run, tmp_path):
    from flexmpc.report.figures import ERROR_YLABEL

    fig = run.plot()
    axes = fig.axes
    assert len(axes) == 6  # forces over the tracking error over commands, inner and outer end
    for k in range(2):
        lines = {ln.get_label(): ln for ln in axes[k].get_lines()}
        assert np.array_equal(lines["pid"].get_ydata(), run.y_N[:, k])
        assert np.array_equal(lines["reference"].get_ydata(), run.reference_N[:, k])
        assert np.array_equal(axes[2 + k].get_lines()[0].get_ydata(),
                              run.reference_N[:, k] - run.y_N[:, k])
        assert np.array_equal(axes[4 + k].get_lines()[0].get_ydata(), run.u_V[:, k])
        assert axes[k].get_shared_x_axes().joined(axes[k], axes[2 + k])
    assert axes[0].get_ylabel() == "force (N)" and axes[2].get_ylabel() == ERROR_YLABEL
    assert axes[4].get_ylabel() == "command (V)"
    import matplotlib.pyplot as plt

    plt.close(fig)
    png = run.plot(tmp_path / "run.png", title="a PID run")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    with pytest.raises(InputError, match=r"must end in \.png"):
        run.plot(tmp_path / "run.pdf")
