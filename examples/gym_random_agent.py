"""A random agent on the Gymnasium environment ``flexmpc/FlexurePrinter-v0``.

Random commands soon tilt the roller past the flexures' stroke: the episode ends
``terminated`` (a twin fault) long before it would be ``truncated``.  A small random walk
around the initial command lasts the whole episode.  Any Gymnasium agent (e.g.
stable-baselines3) plugs in where the random actions are drawn.

    python examples/gym_random_agent.py [--episodes 3]
"""

import argparse

import gymnasium as gym
import numpy as np

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--episodes", type=int, default=3)
args = parser.parse_args()

env = gym.make("flexmpc.gym:flexmpc/FlexurePrinter-v0", reference="sine", episode_s=5.0)
print("observation:", env.observation_space)
print("action:     ", env.action_space)

env.action_space.seed(0)  # the random agent's actions: the same run every time
for episode in range(args.episodes):
    obs, info = env.reset(seed=episode)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    end = "terminated " + ",".join(info["faults"]) if terminated else "truncated"
    print(f"random agent, episode {episode}: {steps} steps, return {total:.1f}, {end}")

# a random walk around the initial command: stays within the stroke
rng = np.random.default_rng(0)
obs, info = env.reset(seed=0)
start = env.unwrapped.action_for(info["command_V"])  # the action of the initial command
a = start.copy()
total, steps = 0.0, 0
while True:
    a = np.clip(a + rng.normal(0.0, 0.01, 2), start - 0.1, start + 0.1)
    obs, reward, terminated, truncated, info = env.step(a.astype(np.float32))
    total, steps = total + reward, steps + 1
    if terminated or truncated:
        break
print(f"random walk: {steps} steps, return {total:.1f}, "
      f"{'terminated' if terminated else 'truncated'}; last forces {obs[0]:.2f} / {obs[1]:.2f} N")
env.close()
