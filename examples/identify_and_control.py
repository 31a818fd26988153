"""Identify the twin and control it with the adaptive NN-MPC, in about 20 lines of Python.

    python examples/identify_and_control.py [--samples 20000] [--out examples_out]
"""

import argparse
from pathlib import Path

import flexmpc

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--samples", type=int, default=20_000, help="identification samples (10 ms)")
parser.add_argument("--out", type=Path, default=Path("examples_out"))
args = parser.parse_args()

twin = flexmpc.FlexurePrinterTwin(seed=0)
ident = flexmpc.identify_on_plant(twin, n_samples=args.samples, seed=0)    # pulse train + LM fit
print(f"NARX one-step RMSE on the test split: {ident.metrics['one_step_rmse_N']['mean']:.3f} N")

controller = flexmpc.make_controller("adaptive", model=ident.model,
                                     input_limits_V=twin.input_limits_V)
run = flexmpc.simulate_closed_loop(twin, controller, flexmpc.StepReference(), seed=1)

rmse = flexmpc.rmse_N(run, skip_s=1.0)
print(f"adaptive NN-MPC on the step reference: RMSE {rmse[0]:.3f} / {rmse[1]:.3f} N (inner / outer)")
args.out.mkdir(parents=True, exist_ok=True)
ident.model.save(args.out / "model.npz")
print("->", run.plot(args.out / "identify_and_control.png"))
