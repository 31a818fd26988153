"""The exit status of a run, decided once from its summary (``flexmpc run``, ``flexmpc hmi``).

=====  ==================================================================================
0      the run held: no fault took it to FALLBACK or SAFE, it tracked within ``max_rmse_N``
       after engagement, and it lifted off completely
1      a fault took the run to FALLBACK or SAFE, or the machine was lost (``aborted``)
2      bad input: an option or a file, refused before anything connects; or a model
       identified at another loop delay than the loop shows in its first periods (the run
       stops at once, SAFE)
3      the run went its length without a fault but tracked badly: the RMSE after engagement
       of an end above ``max_rmse_N``, against the set point the controller was given
       (``rmse_setpoint_engaged_N``: the supervisor's rate limit on a step is not the
       controller's error; not judged for an open-loop constant command)
4      the lift-off ended by its timeout (the force did not settle at the lift-off force)
=====  ==================================================================================

The first that applies, in the order 2, 1, 3, 4, is the status; the summary's ``outcome`` holds it
with its reason.
"""

from __future__ import annotations

import math

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAULT", "EXIT_LIFTOFF_TIMEOUT", "EXIT_OK", "EXIT_POOR_TRACKING",
           "run_outcome"]

EXIT_OK = 0
EXIT_FAULT = 1
EXIT_BAD_INPUT = 2
EXIT_POOR_TRACKING = 3
EXIT_LIFTOFF_TIMEOUT = 4


def run_outcome(summary: dict, *, max_rmse_N: float | None) -> dict:
    """The run's exit status and why.

    Parameters
    ----------
    summary : dict
        The run's summary (:attr:`~flexmpc.runtime.runner.RunResult.summary`).
    max_rmse_N : float or None
        Largest RMSE after engagement of either end that still counts as tracking, N
        (``None``: not judged).

    Returns
    -------
    dict
        ``exit_status`` (int, the table above) and ``reason`` (str).
    """
    stop = summary.get("stop_cause", "")
    mismatch = (summary.get("loop_delay_periods") or {}).get("mismatch")
    if mismatch:
        return {"exit_status": EXIT_BAD_INPUT, "reason": mismatch}
    if summary.get("aborted"):
        return {"exit_status": EXIT_FAULT, "reason": f"aborted: {stop}"}
    for t in summary.get("transitions", []):
        if t["to"] in ("SAFE", "FALLBACK") and t["cause"] != stop \
                and not t["cause"].startswith("operator "):
            return {"exit_status": EXIT_FAULT, "reason": f"{t['to']}: {t['cause']}"}
    # the controller's own tracking (its set point, the shaper's rate limit behind a step left
    # out), where the run kept it; else the RMSE against the reference
    rmse = summary.get("rmse_setpoint_engaged_N", summary.get("rmse_engaged_N"))
    if max_rmse_N is not None and rmse is not None and summary.get("tracks_reference", True):
        worst = max((float(v) for v in rmse if v is not None and math.isfinite(float(v))),
                    default=None)
        if worst is not None and worst > max_rmse_N:
            return {"exit_status": EXIT_POOR_TRACKING,
                    "reason": f"RMSE after engagement {worst:.3f} N above {max_rmse_N} N"}
    for w in summary.get("warnings", []):
        if w.get("kind") == "lift-off timeout":
            return {"exit_status": EXIT_LIFTOFF_TIMEOUT, "reason": w["message"]}
    return {"exit_status": EXIT_OK, "reason": "held"}
