"""Follow your own force profile: a print job that ramps up, holds, tilts and ramps down.

A reference is any :class:`flexmpc.Reference` (implement ``values_N(t_s)``) or a table of
times and forces (:class:`flexmpc.ProfileReference`, also from a CSV file).  This one is a
subclass; the PID (no model needed) and, with ``--adaptive``, the NN-MPC follow it.

    python examples/custom_reference.py [--adaptive] [--samples 20000] [--out examples_out]
"""

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import flexmpc


@dataclass(frozen=True)
class PrintJob(flexmpc.Reference):
    """Ramp from ``idle_N`` to ``print_N`` over 1 s, hold, then 0.6 N more on the outer end
    (a wider pattern there), and ramp back; both ends in N."""

    idle_N: float = 11.0
    print_N: float = 13.5
    duration_s: float = 8.0

    def values_N(self, t_s):
        t = np.asarray(t_s, dtype=float)
        level = np.interp(t, [0.0, 1.0, 2.0, 6.5, 7.5], [self.idle_N, self.idle_N, self.print_N,
                                                       self.print_N, self.idle_N])
        tilt = np.where((t >= 4.0) & (t < 6.5), 0.6, 0.0)
        return np.column_stack([level, level + tilt])


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--adaptive", action="store_true", help="also run the adaptive NN-MPC")
parser.add_argument("--samples", type=int, default=20_000)
parser.add_argument("--out", type=Path, default=Path("examples_out"))
args = parser.parse_args()

twin = flexmpc.FlexurePrinterTwin(seed=0)
controllers = {"pid": flexmpc.make_controller("pid", input_limits_V=twin.input_limits_V)}
if args.adaptive:
    model = flexmpc.identify_on_plant(twin, n_samples=args.samples).model
    controllers["adaptive"] = flexmpc.make_controller(
        "adaptive", model=model, input_limits_V=twin.input_limits_V)

args.out.mkdir(parents=True, exist_ok=True)
for name, ctrl in controllers.items():
    run = flexmpc.simulate_closed_loop(twin, ctrl, PrintJob(), seed=1)
    r = flexmpc.rmse_N(run, skip_s=0.5)
    print(f"{name}: RMSE {r[0]:.3f} / {r[1]:.3f} N on the print job")
    print("->", run.plot(args.out / f"custom_reference_{name}.png", title=f"{name}: a print job"))
