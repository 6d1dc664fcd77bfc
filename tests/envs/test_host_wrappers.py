"""`--discretize` and `--discrete-actions` on Gymnasium envs (host envs): the native wrappers' bins
and levels exactly, Gymnasium's own dynamics under them, Blackjack's Tuple as one index, and the
one-sentence refusal of a 2-D Box action."""

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import qlearn
from qlearn.envs import HostEnv, discrete_actions, discretize, make
from qlearn.envs.wrappers import gymnasium_action, gymnasium_observation
from qlearn.errors import QlearnError

BOUNDS = {"low": [-2.4, -2.0, -0.21, -2.0], "high": [2.4, 2.0, 0.21, 2.0]}


def test_a_discretized_host_env_bins_as_the_native_wrapper():
    native = discretize(make("CartPole-v1"), bins=[3, 4, 5, 6], **BOUNDS)
    host = discretize(make(gymnasium.make("CartPole-v1")), bins=[3, 4, 5, 6], **BOUNDS)
    assert isinstance(host, HostEnv) and host.spec.n_states == native.spec.n_states == 360
    rng = np.random.default_rng(0)
    for obs in rng.uniform(-3.0, 3.0, (500, 4)).astype(np.float32):  # inside, on and past the bounds
        assert host.observation(obs) == int(native.observation(obs))
    # The host loop steps the wrapped Gymnasium env: its observations are those indices.
    raw, _ = gymnasium.make("CartPole-v1").reset(seed=3)
    assert host.reset(seed=3)[0] == int(native.observation(raw))
    assert host.wrapper_configs() == [native.wrapper_config()]


def test_host_discrete_actions_are_the_native_levels_on_gymnasium_dynamics():
    host = discrete_actions(make("MountainCarContinuous-v0"), n=5)
    assert host.spec.n_actions == 5 and host.action_space == spaces.Discrete(5)
    levels = [float(host.action(i)[0]) for i in range(5)]
    assert levels == [-1.0, -0.5, 0.0, 0.5, 1.0]  # np.linspace(low, high, n), as Pendulum's native -2 ... 2
    raw = gymnasium.make("MountainCarContinuous-v0")
    host.reset(seed=7)
    raw.reset(seed=7)
    for index in [4, 4, 0, 2, 3, 1]:
        obs, reward, *_ = host.step(index)
        raw_obs, raw_reward, *_ = raw.step(np.array([levels[index]], np.float32))
        np.testing.assert_array_equal(obs, raw_obs)
        assert reward == raw_reward
    assert host.wrapper_configs() == [{"kind": "discrete_actions", "n": 5}]
    assert gymnasium_action(host, 4).tolist() == [1.0]


class Plane(gymnasium.Env):
    """A 2-D Box action (HalfCheetah's is 6-D; MuJoCo is not installed)."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)


def test_a_two_dimensional_box_action_is_refused_in_one_sentence():
    with pytest.raises(QlearnError, match=r"2-dimensional continuous action space .* --algo td3 or --algo sac.*"
                                          r"--discrete-actions bins only") as refusal:
        discrete_actions(make(Plane()), n=5)
    assert "\n" not in str(refusal.value)


def test_blackjack_trains_on_one_state_index_and_acts_on_the_raw_tuple(tmp_path):
    env = make("Blackjack-v1")
    assert env.spec.n_states == 704 and env.observation_space == spaces.Discrete(704)
    for raw in [(4, 1, 0), (21, 10, 1), (12, 5, 1)]:
        assert env.observation(raw) == np.ravel_multi_index(raw, (32, 11, 2)) == gymnasium_observation(env, raw)
    run = qlearn.run(env="Blackjack-v1", algo="q-learning", episodes=300, seeds=1, eval_episodes=5, out=tmp_path / "bj",
                     progress=False, tie_break="first")
    loaded = qlearn.load(run.path)
    table = loaded.qtable[0]
    assert np.count_nonzero(table) > 0  # it learned on the indices
    for raw in [(13, 2, 0), (20, 10, 0), (16, 7, 1)]:
        assert loaded.act(raw) == int(np.argmax(table[np.ravel_multi_index(raw, (32, 11, 2))]))
