"""Compare two ``flexmpc reproduce`` results.json files, timing keys excluded.

Prints every number, string or length that differs (with its path) and the count of values
compared; exits 0 when they are the same, 1 otherwise.  Timing keys (wall-clock times of fits,
predictions, solver steps and tasks) differ from run to run and are left out; so is ``meta``'s
record of the machine and the date.

    python scripts/diff_results.py before/results.json after/results.json [--rtol 0]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys

#: Keys whose values are measured wall-clock time (or describe the run, not the results).
TIMING = re.compile(
    r"(^|_)(wall_s|fit_time_s|predict_time_s|collect_time_s|task_time_s|solve_time(_\w+)?|"
    r"elapsed\w*|speedup\w*)$|(_ms|_us)$"
    r"|^(machine|date_utc|created_utc|host|python|platform|versions|timing|wall_clock|times_s)$"
)
#: Sections that are timings as a whole (Tables VI and VII: the solver's step times and their
#: shares), left out with their verdict texts.
TIMING_SECTIONS = ("/table6", "/table7")


def _walk(a, b, path, out, counter, rtol):
    if path in TIMING_SECTIONS:
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if TIMING.search(str(k)):
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'after' if k not in a else 'before'}")
                continue
            _walk(a[k], b[k], f"{path}/{k}", out, counter, rtol)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _walk(x, y, f"{path}[{i}]", out, counter, rtol)
    else:
        counter[0] += 1
        if isinstance(a, float) and isinstance(b, float):
            same = (math.isnan(a) and math.isnan(b)) or a == b or (
                rtol > 0 and abs(a - b) <= rtol * max(abs(a), abs(b)))
        else:
            same = a == b
        if not same:
            out.append(f"{path}: {a!r} != {b!r}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--rtol", type=float, default=0.0, help="relative tolerance of floats")
    ap.add_argument("--most", type=int, default=60, help="differences printed at most")
    args = ap.parse_args()
    with open(args.before) as f:
        a = json.load(f)
    with open(args.after) as f:
        b = json.load(f)
    out: list[str] = []
    counter = [0]
    _walk(a, b, "", out, counter, args.rtol)
    for line in out[: args.most]:
        print(line)
    if len(out) > args.most:
        print(f"... {len(out) - args.most} more")
    print(f"{counter[0]} values compared, {len(out)} differences (timing keys excluded)")
    return 1 if out else 0


if __name__ == "__main__":
    sys.exit(main())
