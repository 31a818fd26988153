"""Your own machine: plant parameters from a TOML file, identified and controlled.

Here a stiffer stamp (3 MPa instead of 1.5), more runout (25 um) and a faster web (5 mm/s),
written as the ``[plant]`` table that ``flexmpc ... --plant P.toml`` also reads (every key and
its range: ``docs/twin.md``).  The adaptive NN-MPC is identified on and controls that plant.

    python examples/own_plant.py [--samples 20000] [--out examples_out]
"""

import argparse
from pathlib import Path

import flexmpc

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--samples", type=int, default=20_000)
parser.add_argument("--out", type=Path, default=Path("examples_out"))
args = parser.parse_args()

args.out.mkdir(parents=True, exist_ok=True)
toml = args.out / "my_plant.toml"
toml.write_text("[plant]\nstamp_modulus_MPa = 3.0\nrunout_um = 25.0\nweb_speed_mm_per_s = 5.0\n")
params = flexmpc.PlantParams.from_toml(toml)          # validated: a bad key or value is named
twin = flexmpc.FlexurePrinterTwin(params, seed=0)

y0 = twin.reset(seed=0)
print(f"{toml.name}: stamp {params.stamp_modulus_MPa} MPa, runout {params.runout_um} um; "
      f"force at the initial command {y0[0]:.2f} / {y0[1]:.2f} N")
ident = flexmpc.identify_on_plant(twin, n_samples=args.samples, seed=0)
print(f"NARX one-step RMSE: {ident.metrics['one_step_rmse_N']['mean']:.3f} N")
ctrl = flexmpc.make_controller("adaptive", model=ident.model, input_limits_V=twin.input_limits_V)
run = flexmpc.simulate_closed_loop(twin, ctrl, flexmpc.SineReference(), seed=1)
r = flexmpc.rmse_N(run, skip_s=1.0)
print(f"adaptive NN-MPC on the sine reference: RMSE {r[0]:.3f} / {r[1]:.3f} N")
print("->", run.plot(args.out / "own_plant.png", title="adaptive NN-MPC on my plant"))
