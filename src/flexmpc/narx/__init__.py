"""The NARX map shared by identification and control: its weights, scaling and rollout.

A low layer: it imports nothing of flexmpc but :mod:`flexmpc.errors`; :mod:`flexmpc.ident`
and :mod:`flexmpc.control` both import it (and not each other).
"""

from flexmpc.narx.rollout import free_run, input_sequence, rollout, rollout_ref, tanh
from flexmpc.narx.weights import NarxWeights, check_sample_period

__all__ = ["NarxWeights", "check_sample_period", "free_run", "input_sequence", "rollout",
           "rollout_ref", "tanh"]
