"""The Gymnasium environment: the ecosystem's checker, seeding, termination, reward, options."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import examples

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from flexmpc import make_controller  # noqa: E402
from flexmpc.errors import InputError  # noqa: E402
from flexmpc.gym import ENV_ID, OBSERVATION_NAMES, FlexurePrinterEnv  # noqa: E402
from flexmpc.sim import ConstantReference, StepReference  # noqa: E402


@pytest.mark.parametrize("kwargs", [{}, {"reference": "sine", "episode_s": 2.0}])
def test_check_env_passes_on_the_registered_environment(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    assert isinstance(env.unwrapped, FlexurePrinterEnv)
    check_env(env.unwrapped)  # warnings are errors in this suite
    assert env.observation_space.shape == (len(OBSERVATION_NAMES),)
    env.close()


def test_check_env_on_voltage_actions_only_advises_a_normalized_space():
    env = gym.make(ENV_ID, action_type="voltage", episode_s=1.0)
    with pytest.warns(UserWarning, match="symmetric and normalized") as record:
        check_env(env.unwrapped)
    assert len(record) == 1, [str(w.message) for w in record]


def test_the_module_path_form_registers_on_make():
    env = gym.make("flexmpc.gym:flexmpc/FlexurePrinter-v0", episode_s=0.1)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def _episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards)


def test_same_seed_same_episode_and_other_seed_another():
    actions = np.random.default_rng(3).uniform(-0.3, 0.3, size=(300, 2)).astype(np.float32)
    env_a = gym.make(ENV_ID, reference="sine")
    env_b = gym.make(ENV_ID, reference="sine")
    obs_a, rew_a = _episode(env_a, 11, actions)
    obs_b, rew_b = _episode(env_b, 11, actions)
    assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b)
    obs_c, _ = _episode(env_b, 12, actions)
    assert not np.array_equal(obs_a, obs_c)  # other noise and runout
    # a reset without seed continues the seeded stream, also reproducibly
    _episode(env_a, 5, actions[:10])
    _episode(env_b, 5, actions[:10])
    assert np.array_equal(_episode(env_a, None, actions)[0], _episode(env_b, None, actions)[0])


def test_stroke_limit_terminates_and_a_safe_command_runs_to_truncation():
    env = FlexurePrinterEnv(episode_s=0.5)
    env.reset(seed=0)
    steps, term = 0, False
    while not term and steps < 50:
        # inner end pushed, outer end pulled: the roller tilts past the flexure's stroke
        _, _, term, trunc, info = env.step(np.array([1.0, -1.0], dtype=np.float32))
        steps += 1
    assert term and not trunc and "stroke_limit" in info["faults"]
    assert steps < 50
    env.reset(seed=0)
    hold = env.action_for(env.params.initial_command_V)
    assert np.allclose(env.command_V(hold), env.params.initial_command_V, atol=1e-6)
    steps = 0
    while True:
        _, _, term, trunc, info = env.step(hold.astype(np.float32))
        steps += 1
        if term or trunc:
            break
    assert trunc and not term and steps == env.episode_steps == 50
    assert info["time_s"] == pytest.approx(0.5)


def test_reward_is_the_squared_error_and_move_penalty():
    env = FlexurePrinterEnv(reference=ConstantReference(level_N=(11.0, 14.0)), move_penalty=0.5,
                            action_type="voltage")
    obs, _ = env.reset(seed=1)
    assert np.allclose(obs[2:4], [11.0, 14.0]) and np.allclose(obs[4:], [4.75, 1.0])
    for u in ([4.0, 1.5], [4.2, 1.2], [7.5, -4.0]):
        new, reward, *_ , info = env.step(np.array(u, dtype=np.float32))
        du = info["command_V"] - obs[4:].astype(float)
        want = -np.sum((new[:2].astype(float) - obs[2:4]) ** 2) - 0.5 * np.sum(du**2)
        assert reward == pytest.approx(want, rel=1e-5)
        assert np.allclose(new[4:], info["command_V"])
        obs = new
    assert np.allclose(info["command_V"], [7.0, -3.0])  # clipped to the command range


def test_a_pid_through_the_environment_tracks_the_step_reference():
    """The observation's set point is the one the next reading is scored on: a controller
    driven only by observations tracks it."""
    env = FlexurePrinterEnv(reference=StepReference(levels_N=(12.0, 14.0), hold_s=2.0),
                            action_type="voltage")
    obs, _ = env.reset(seed=0)
    pid = make_controller("pid", input_limits_V=env.twin.input_limits_V)
    pid.reset(np.tile(obs[:2], (4, 1)), np.tile(obs[4:], (4, 1)))
    errors = []
    while True:
        u = pid.step(obs[:2].astype(float), obs[None, 2:4].astype(float))
        obs, reward, term, trunc, _ = env.step(u.astype(np.float32))
        errors.append(-reward)
        if term or trunc:
            break
    assert trunc and not term
    # errors[j] scores y(j + 1): from 1 s after each level change (at 0 and 2 s) to the next
    settled = np.r_[errors[99:199], errors[299:]]
    # simulate_closed_loop with this PID and reference gives 0.061 N (seed 0)
    assert np.sqrt(np.mean(settled)) < 0.1


def test_plant_toml_and_bad_options(tmp_path):
    toml = tmp_path / "p.toml"
    toml.write_text("[plant]\ncommand_min_V = [1.0, -2.0]\ncommand_max_V = [6.0, 3.0]\n")
    env = FlexurePrinterEnv(plant=toml, action_type="voltage")
    assert np.allclose(env.action_space.low, [1.0, -2.0])
    assert np.allclose(env.action_space.high, [6.0, 3.0])
    norm = FlexurePrinterEnv(plant=toml)
    assert np.allclose(norm.command_V(np.array([-1.0, 1.0])), [1.0, 3.0])
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\nrunout_um = -4\n")
    with pytest.raises(InputError, match="runout_um"):
        FlexurePrinterEnv(plant=bad)
    with pytest.raises(InputError, match="action_type"):
        FlexurePrinterEnv(action_type="bang")
    with pytest.raises(InputError, match="episode_s"):
        FlexurePrinterEnv(episode_s=0)
    with pytest.raises(InputError, match="reference"):
        FlexurePrinterEnv(reference="zigzag")
    env.reset(seed=0)
    with pytest.raises(InputError, match="unknown"):
        env.reset(options={"temperature": 3})
    with pytest.raises(InputError, match="u0_V"):
        env.reset(options={"u0_V": (9.0, 0.0)})
    obs, _ = env.reset(seed=0, options={"u0_V": (5.0, 1.0)})
    assert np.allclose(obs[4:], [5.0, 1.0])
    with pytest.raises(InputError, match="action"):
        env.step(np.array([np.nan, 0.0]))


@settings(max_examples=examples(25), deadline=None)
@given(
    actions=st.lists(
        st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)), min_size=1, max_size=40
    ),
    seed=st.integers(0, 2**31 - 1),
    voltage=st.booleans(),
)
def test_any_actions_keep_observations_in_the_space_and_rewards_non_positive(actions, seed,
                                                                             voltage):
    env = FlexurePrinterEnv(episode_s=0.3, action_type="voltage" if voltage else "normalized")
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    for a in actions:
        obs, reward, term, trunc, info = env.step(np.asarray(a, dtype=np.float32))
        assert env.observation_space.contains(obs)
        assert reward <= 0.0 and np.isfinite(reward)
        lo, hi = env.twin.input_limits_V[:, 0], env.twin.input_limits_V[:, 1]
        assert np.all(info["command_V"] >= lo) and np.all(info["command_V"] <= hi)
        if term or trunc:
            break


# ------------------------------------------ issue 22, D20 (and D12's plant="/dev/zero")
def test_step_before_reset_and_after_the_episode_ended_is_refused():
    from gymnasium.error import ResetNeeded

    env = FlexurePrinterEnv(episode_s=0.05)
    hold = env.action_for(env.params.initial_command_V)
    with pytest.raises(ResetNeeded, match="before reset"):
        env.step(hold)
    env.reset(seed=0)
    for _ in range(env.episode_steps):
        *_, term, trunc, _ = env.step(hold)
    assert trunc and not term
    with pytest.raises(ResetNeeded, match="ended"):
        env.step(hold)
    env.reset(seed=0)  # a reset starts the next one
    while True:  # the roller tilted past its stroke: terminated, never stepped on
        *_, term, trunc, _ = env.step(np.array([1.0, -1.0], dtype=np.float32))
        if term or trunc:
            break
    assert term
    with pytest.raises(ResetNeeded, match="ended"):
        env.step(hold)


@pytest.mark.parametrize("kwargs, param", [
    ({"episode_s": True}, "episode_s"), ({"episode_s": "1"}, "episode_s"),
    ({"episode_s": 1e9}, "episode_s"), ({"episode_s": float("nan")}, "episode_s"),
    ({"move_penalty": "x"}, "move_penalty"), ({"move_penalty": True}, "move_penalty"),
    ({"move_penalty": [1.0]}, "move_penalty"), ({"action_type": ["voltage"]}, "action_type"),
    ({"action_type": np.array([1, 2])}, "action_type"), ({"plant": 3}, "plant"),
    ({"plant": "/dev/zero"}, "plant"), ({"reference": 3}, "reference"),
])
def test_bad_arguments_raise_input_error_naming_the_parameter(kwargs, param):
    with pytest.raises(InputError, match=param):
        FlexurePrinterEnv(**kwargs)


def test_the_episode_length_is_capped_by_the_memory_of_its_set_points():
    from flexmpc.gym.env import MAX_EPISODE_STEPS

    with pytest.raises(InputError, match=rf"at most {MAX_EPISODE_STEPS} steps") as err:
        FlexurePrinterEnv(episode_s=1e9)
    assert "10000.0" in str(err.value)  # the largest episode_s, s, at 10 ms
    env = FlexurePrinterEnv(episode_s=MAX_EPISODE_STEPS * 0.01)
    assert env.episode_steps == MAX_EPISODE_STEPS


def test_a_plant_device_is_refused_before_reading(tmp_path):
    with pytest.raises(InputError, match="neither a plant variant"):
        FlexurePrinterEnv(plant="/dev/zero")
    disguised = tmp_path / "zero.toml"
    disguised.symlink_to("/dev/zero")
    with pytest.raises(InputError, match="character device"):
        FlexurePrinterEnv(plant=disguised)


def test_bad_reset_and_step_arguments_raise_input_error():
    env = FlexurePrinterEnv(episode_s=0.1)
    for kwargs, param in (({"seed": True}, "seed"), ({"seed": "x"}, "seed"),
                          ({"seed": -1}, "seed"), ({"options": [1]}, "options"),
                          ({"options": {"u0_V": "ab"}}, "u0_V"),
                          ({"options": {"u0_V": [True, False]}}, "u0_V")):
        with pytest.raises(InputError, match=param):
            env.reset(**kwargs)
    env.reset(seed=0)
    for action in (["a", "b"], None, {1: 2}, [True, False], "xy"):
        with pytest.raises(InputError, match="action"):
            env.step(action)
    with pytest.raises(InputError, match="u_V"):
        env.action_for("ab")
