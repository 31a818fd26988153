"""A run log (Parquet) into pandas, summarised and plotted.

First a short supervised run writes a log: the real-time runner of ``flexmpc run`` with a PID
on the twin, on a simulated clock (no machine, no waiting), stopped at 4.5 s so that the
supervisor ramps to the retract command.  A log of ``flexmpc run`` on a machine reads the same.
The supervisor times each controller step on the wall clock, so on a busy computer a late step
may show as a short DEGRADED band.
Then the log goes into a pandas DataFrame (units in the column names), grouped by supervisor
state, and plotted with matplotlib: forces against the set points, commands, and the
supervisor's state as coloured bands.

    python examples/run_log_pandas.py [--log examples_out/run.parquet]
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import flexmpc  # noqa: E402
from flexmpc.runtime import RunLogWriter, Runner, SimulatedClock, SimulatedMachine, Supervisor  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--log", type=Path, default=Path("examples_out") / "run.parquet")
args = parser.parse_args()

# 1. a supervised run that writes a log ------------------------------------------------------
twin = flexmpc.FlexurePrinterTwin(seed=0)
pid = flexmpc.make_controller("pid", input_limits_V=twin.input_limits_V)
supervisor = Supervisor(pid, twin.input_limits_V, twin.control_period_s)
path, i = args.log, 2
while path.exists():  # a run log is never overwritten: take the next free name
    path, i = args.log.with_name(f"{args.log.stem}-{i}{args.log.suffix}"), i + 1
log = RunLogWriter(path)
runner = Runner(SimulatedMachine(twin, seed=0), supervisor,
                flexmpc.StepReference(levels_N=(12.0, 13.0, 11.5, 12.5), hold_s=1.2),
                clock=SimulatedClock(), log=log)
runner.on_period = lambda r, t_s: r.request_stop("end of the print job") if t_s >= 4.5 else None
runner.run(6.0)
log.close()

# 2. the log in pandas -----------------------------------------------------------------------
df = flexmpc.read_run_log(path)
print(f"{path}: {len(df)} rows, columns {', '.join(df.columns[:8])}, ...")
df["error_inner_N"] = df["force_inner_N"] - df["ref_inner_N"]
df["error_outer_N"] = df["force_outer_N"] - df["ref_outer_N"]
by_state = df.groupby("state").agg(
    periods=("time_s", "size"), mean_abs_error_inner_N=("error_inner_N", lambda e: e.abs().mean()),
    mean_abs_error_outer_N=("error_outer_N", lambda e: e.abs().mean()),
)
print(by_state.round(3).to_string())
print("transitions:")
for _, row in df[df["transition"] != ""].iterrows():
    print(f"  {row['time_s']:6.2f} s  {row['transition']}")

# 3. the plot --------------------------------------------------------------------------------
colors = {"RUNNING": "#2ca02c", "DEGRADED": "#ff7f0e", "FALLBACK": "#9467bd", "SAFE": "#d62728",
          "DISARMED": "#7f7f7f", "APPROACH": "#17becf", "LIFTOFF": "#bcbd22"}
fig, axes = plt.subplots(4, 1, figsize=(11, 9.5), sharex=True,
                         gridspec_kw={"height_ratios": [2.2, 1.6, 1.6, 0.45]})
in_contact = df["state"].isin(["RUNNING", "DEGRADED", "FALLBACK"])
for end, color, ls in (("inner", "#1f77b4", "-"), ("outer", "#d62728", "--")):
    axes[0].plot(df["time_s"], df[f"force_{end}_N"], color=color, ls=ls, lw=0.9,
                 label=f"force, {end}")
    axes[1].plot(df["time_s"], df[f"error_{end}_N"].where(in_contact), color=color, lw=0.8,
                 label=end)
    axes[2].step(df["time_s"], df[f"u_{end}_V"], where="post", color=color, lw=0.9, label=end)
axes[0].plot(df["time_s"], df["ref_inner_N"], color="k", lw=1.0, ls=":", label="set point")
axes[0].set_ylabel("force (N)")
axes[0].legend(fontsize=8, ncol=3, loc="lower left")
axes[0].set_title("A supervised run from its Parquet log (PID on the twin)")
axes[1].axhline(0.0, color="k", lw=0.6)
axes[1].set_ylabel("force - set point (N)")
axes[1].set_title("tracking error while in contact", fontsize=9)
axes[1].legend(fontsize=8, loc="lower left")
axes[2].set_ylabel("command (V)")
axes[2].legend(fontsize=8, loc="lower left")
# the supervisor's state as bands: one per run of equal states
runs = (df["state"] != df["state"].shift()).cumsum()
for _, seg in df.groupby(runs):
    state = seg["state"].iloc[0]
    axes[3].axvspan(seg["time_s"].iloc[0], seg["time_s"].iloc[-1] + 0.01,
                    color=colors.get(state, "k"), lw=0)
axes[3].set_yticks([])
axes[3].set_ylabel("state", rotation=0, ha="right", va="center")
states = list(df["state"].unique())
axes[3].legend([plt.Rectangle((0, 0), 1, 1, color=colors.get(s, "k")) for s in states], states,
               ncol=len(states), fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -1.0))
axes[3].set_xlabel("time (s)")
for ax in axes[:3]:
    ax.grid(True, alpha=0.3)
fig.tight_layout()
png = path.with_suffix(".png")
fig.savefig(png, dpi=120)
print("->", png)
