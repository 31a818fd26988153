"""How long the long commands take on the reference machine: one table of measured runs.

Each :class:`Measured` row is one run of a command line on the reference machine
(:data:`REFERENCE_MACHINE`), with the load average beside it.  The commands' ``--help``
(:func:`time_help`) and the table of ``docs/performance.md`` (:func:`markdown_table`, written
there by ``scripts/command_times.py``; a test holds the two equal) are drawn from
:data:`TIMES`, so a time is stated in one place.  A command whose defaults take more than ten
seconds has a row at its defaults.

The help texts round the times generously (:func:`about`); the machine is shared, and the load
average beside each time says how busy it was.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["REFERENCE_MACHINE", "Measured", "TIMES", "about", "time_help", "markdown_table"]

#: The machine the times were measured on.
REFERENCE_MACHINE = "2-core AMD EPYC virtual machine, 24 GiB, shared with other work"


@dataclass(frozen=True)
class Measured:
    """One timed run of a command line.

    Attributes
    ----------
    label : str
        How the run differs from the command's defaults, as the help says it ("at the
        defaults", "with --quick").
    command : str
        The command line as run, ``flexmpc`` first.
    wall_s : float
        Its wall time, s.
    load : tuple of float
        The one-minute load average when it started and when it ended (2 cores: at 2 both
        are busy).
    """

    label: str
    command: str
    wall_s: float
    load: tuple[float, float]


#: The measured runs, by command name (as ``flexmpc --help`` lists the commands).
TIMES: dict[str, tuple[Measured, ...]] = {
    "demo": (
        Measured("at the defaults", "flexmpc demo --out demo_out", 47.3, (1.01, 1.38)),
        Measured("with --quick", "flexmpc demo --quick --out demo_quick", 22.3, (5.21, 4.31)),
    ),
    "identify": (
        Measured("at the defaults", "flexmpc identify --out m.npz --json id.json", 39.5,
                 (0.89, 1.24)),
    ),
    "compare": (
        Measured("at the defaults", "flexmpc compare --model m.npz --json table4.json", 15.9,
                 (0.89, 0.92)),
    ),
    "tune-pid": (
        Measured("at the defaults", "flexmpc tune-pid --json gains.json", 1422.1,
                 (1.24, 2.23)),
    ),
    "reproduce": (
        Measured("at the defaults", "flexmpc reproduce --out repro_full", 640.4, (1.98, 9.59)),
        Measured("with --quick", "flexmpc reproduce --quick --out repro_quick", 78.4,
                 (9.59, 5.21)),
    ),
    "bench": (
        Measured("at the defaults", "flexmpc bench", 83.2, (0.92, 1.01)),
        Measured("with --quick", "flexmpc bench --quick", 17.9, (4.31, 3.80)),
    ),
}


def about(seconds: float) -> str:
    """``seconds`` rounded generously for a reader: "about 50 s", "about 6 min", "about 1.5 h".

    Below 90 s to the nearest 10 s (at least 10 s); below 10 min to the minute; below an hour
    to five minutes; beyond, to the half hour.
    """
    if not seconds > 0:
        raise ValueError(f"a measured time must be positive, got {seconds!r}")
    if seconds < 90:
        return f"about {max(10, 10 * round(seconds / 10))} s"
    minutes = seconds / 60
    if minutes < 10:
        return f"about {round(minutes)} min"
    if minutes < 60:
        return f"about {5 * round(minutes / 5)} min"
    hours = round(2 * minutes / 60) / 2
    return f"about {hours:g} h"


def time_help(name: str) -> str:
    """The help paragraph of command ``name`` stating its measured times."""
    runs = TIMES[name]
    parts = "; ".join(f"{about(m.wall_s)} {m.label}" for m in runs)
    return (f"Time on the reference machine ({REFERENCE_MACHINE.split(',')[0]}, shared; one "
            f"run each, docs/performance.md has the load beside it): {parts}.")


def markdown_table() -> str:
    """The table of ``docs/performance.md``: every measured run, its time and load."""
    rows = ["| command | run | wall time | load average, start / end |", "|---|---|---:|---:|"]
    for name, runs in TIMES.items():
        for m in runs:
            rows.append(f"| `{name}` | `{m.command}` | {m.wall_s:.0f} s ({about(m.wall_s)}) "
                        f"| {m.load[0]:.1f} / {m.load[1]:.1f} |")
    return "\n".join(rows)
