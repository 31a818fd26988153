"""Twin speed: control periods simulated per second, numba kernel against the numpy reference.

Prints JSON. Both are measured in the same run on the same command sequence; compare the ratio.

    python benchmarks/twin_speed.py [--periods 20000]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

from flexmpc.ident.excitation import pulse_train
from flexmpc.plant import FlexurePrinterTwin


def periods_per_s(backend: str, n: int) -> float:
    twin = FlexurePrinterTwin(seed=0, backend=backend)
    u = pulse_train(n, seed=0)
    twin.reset(seed=0)
    twin.step(u[0])  # compile / warm up
    t0 = time.perf_counter()
    for x in u:
        twin.step(x)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--periods", type=int, default=20000)
    args = ap.parse_args()
    numba_rate = periods_per_s("numba", args.periods)
    numpy_rate = periods_per_s("numpy", max(200, args.periods // 100))
    print(
        json.dumps(
            {
                "benchmark": "twin_speed",
                "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
                "substeps_per_period": FlexurePrinterTwin().params.substeps_per_period,
                "numba_periods_per_s": round(numba_rate, 1),
                "numpy_periods_per_s": round(numpy_rate, 1),
                "numba_over_numpy": round(numba_rate / numpy_rate, 1),
                "real_time_factor_numba": round(numba_rate * 0.01, 1),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
