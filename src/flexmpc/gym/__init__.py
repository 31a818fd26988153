"""Gymnasium interface: ``import flexmpc.gym`` registers ``flexmpc/FlexurePrinter-v0``.

Needs the optional ``gymnasium`` package (``pip install 'flexmpc[gym]'``).

Examples
--------
>>> import gymnasium as gym
>>> env = gym.make("flexmpc.gym:flexmpc/FlexurePrinter-v0", reference="sine")  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)                                              # doctest: +SKIP
"""

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "flexmpc.gym needs the gymnasium package: pip install 'flexmpc[gym]'"
    ) from exc

from flexmpc.gym.env import ACTION_TYPES, OBSERVATION_NAMES, FlexurePrinterEnv

__all__ = ["ENV_ID", "FlexurePrinterEnv", "OBSERVATION_NAMES", "ACTION_TYPES"]

#: The registered id of :class:`FlexurePrinterEnv`.
ENV_ID = "flexmpc/FlexurePrinter-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="flexmpc.gym.env:FlexurePrinterEnv")
