"""Wrappers: hand-checked bins, Pendulum's discrete torques against Gymnasium, normalisation,
jit and vmap, and Q-learning on a discretized CartPole beating the random policy."""

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qlearn
from classic_parity import native_state, random_states
from qlearn.envs import discrete_actions, discretize, make, normalize_observation, observation_stats
from qlearn.errors import QlearnError

CARTPOLE_BOUNDS = {"low": [-2.4, -2.0, -0.21, -2.0], "high": [2.4, 2.0, 0.21, 2.0]}


def test_bins_by_hand():
    env = discretize(make("MountainCar-v0"), bins=[3, 2])  # position bins of 0.6, velocity split at 0
    assert env.spec.n_states == 6 and env.spec.obs_shape == () and env.spec.n_actions == 3
    cases = [((-1.0, -0.01), 0), ((-0.5, 0.01), 1 * 2 + 1), ((0.0, -0.07), 2 * 2 + 0), ((-0.61, 0.0), 0 * 2 + 1),
             ((-5.0, 1.0), 0 * 2 + 1), ((9.0, -1.0), 2 * 2 + 0)]  # the last two: clipped into the end bins
    for (position, velocity), index in cases:
        state = native_state("MountainCar-v0", [position, velocity])
        assert int(env.observe(state)) == index, (position, velocity)
        assert int(env.observe(state)) == np.ravel_multi_index(tuple(env.bin_indices(env.env.observe(state))), (3, 2))


def test_cartpole_bins_with_partial_bounds():
    env = discretize(make("CartPole-v1"), bins=[1, 2, 4, 3], low=[None, -1.0, -0.2, -1.5], high=[None, 1.0, 0.2, 1.5])
    assert env.spec.n_states == 24 and list(env.low) == [-4.800000190734863, -1.0, -0.2, -1.5]
    state = native_state("CartPole-v1", [3.0, 0.5, -0.15, 10.0])
    assert np.asarray(env.bin_indices(env.env.observe(state))).tolist() == [0, 1, 0, 2]
    assert int(env.observe(state)) == 1 * 12 + 0 * 3 + 2


def test_bad_discretize_input_is_one_sentence():
    with pytest.raises(QlearnError, match=r"dimension\(s\) \[1, 3\] are unbounded") as error:
        discretize(make("CartPole-v1"), bins=6)
    assert "\n" not in str(error.value)
    with pytest.raises(QlearnError, match="bins="):
        discretize(make("CartPole-v1"), bins=[6, 6], **CARTPOLE_BOUNDS)
    with pytest.raises(QlearnError, match="bins="):
        discretize(make("MountainCar-v0"), bins=0)
    with pytest.raises(QlearnError, match="below"):
        discretize(make("MountainCar-v0"), bins=4, low=0.0, high=0.0)
    with pytest.raises(QlearnError, match="low="):
        discretize(make("MountainCar-v0"), bins=4, low=[0.0])
    with pytest.raises(QlearnError, match="1-D Box"):
        discretize(make("Taxi-v4"), bins=4)
    with pytest.raises(QlearnError, match="discrete"):
        discrete_actions(make("CartPole-v1"))
    with pytest.raises(QlearnError, match="n="):
        discrete_actions(make("Pendulum-v1"), n=1)
    with pytest.raises(QlearnError, match="positive std"):
        normalize_observation(make("MountainCar-v0"), mean=[0, 0], std=[1, 0])
    with pytest.raises(QlearnError, match="needs 1-D Box observations, but the env has discrete states"):
        discretize(make("Blackjack-v1"), bins=2)  # a host env, whose Tuple of Discrete is one state index
    with pytest.raises(QlearnError, match="native env"):
        normalize_observation(make(gymnasium.make("CartPole-v1")), mean=0.0, std=1.0)
    with pytest.raises(QlearnError, match="wrapped env"):
        qlearn.to_gymnasium(discretize(make("MountainCar-v0"), bins=2))


def test_pendulum_discrete_torques_match_gymnasium():
    env = discrete_actions(make("Pendulum-v1"), n=5)
    assert env.spec.n_actions == 5 and env.spec.action_shape == () and env.levels.tolist() == [[-2], [-1], [0], [1], [2]]
    gym_env = gymnasium.make("Pendulum-v1").unwrapped
    gym_env.reset(seed=0)
    rng = np.random.default_rng(1)
    step = jax.jit(lambda s, a: env.step_env(jnp.zeros(env.noise_size), s, a, env.default_params))
    for state in random_states("Pendulum-v1", rng, 40):
        for index in range(5):
            gym_env.state = state.copy()
            gym_obs, gym_reward, *_ = gym_env.step(np.asarray([env.levels[index, 0]], np.float32))
            moved, reward, terminated, _ = step(native_state("Pendulum-v1", state), index)
            np.testing.assert_allclose(env.observe(moved), gym_obs, rtol=1e-5, atol=1e-5)
            assert float(reward) == pytest.approx(gym_reward, rel=1e-5, abs=1e-5) and not bool(terminated)


def test_normalize_observation_and_its_stats():
    env = make("MountainCar-v0")
    mean, std = observation_stats(env, jax.random.key(0), steps=20_000)
    assert mean.shape == std.shape == (2,) and mean.dtype == np.float32
    assert -1.2 <= mean[0] <= 0.6 and (std > 0).all()
    normalized = normalize_observation(env, mean, std)
    state = native_state("MountainCar-v0", [-0.5, 0.01])
    np.testing.assert_allclose(normalized.observe(state), (np.float32([-0.5, 0.01]) - mean) / std, rtol=1e-6)
    # Fresh random play through the wrapper is standardized.
    again_mean, again_std = observation_stats(normalized, jax.random.key(1), steps=20_000)
    np.testing.assert_allclose(again_mean, 0.0, atol=0.15)
    np.testing.assert_allclose(again_std, 1.0, atol=0.15)
    assert normalized.spec.obs_low[0] == pytest.approx((-1.2 - mean[0]) / std[0], rel=1e-5)
    assert observation_stats(make("Pendulum-v1"), jax.random.key(2), steps=500)[0].shape == (3,)


WRAPPED = {
    "discretize": lambda: discretize(make("CartPole-v1"), bins=[1, 4, 8, 8], **CARTPOLE_BOUNDS),
    "discrete_actions": lambda: discrete_actions(make("Pendulum-v1"), n=7),
    "normalize": lambda: normalize_observation(make("Acrobot-v1"), mean=0.0, std=2.0),
    "stacked": lambda: discretize(discrete_actions(make("Pendulum-v1"), 3), bins=[4, 4, 3]),
}


@pytest.mark.parametrize("name", WRAPPED)
def test_wrappers_jit_and_vmap(name):
    env = WRAPPED[name]()
    keys = jax.random.split(jax.random.key(0), 8)
    obs, state = jax.jit(jax.vmap(env.reset))(keys)
    actions = jnp.arange(8) % env.spec.n_actions
    step = jax.jit(jax.vmap(env.step))
    for _ in range(30):
        obs, state, reward, terminated, truncated, info = step(keys, state, actions)
    assert obs.shape == (8, *env.spec.obs_shape) and reward.shape == (8,)
    if env.spec.is_tabular:
        assert obs.dtype == jnp.int32 and (obs >= 0).all() and (obs < env.spec.n_states).all()
        np.testing.assert_array_equal(info["final_observation"][~(terminated | truncated)], obs[~(terminated | truncated)])
    else:
        assert obs.dtype == jnp.float32
    assert qlearn.make(env) is env and "Wrapper" not in repr(env)


def test_q_learning_on_discretized_cartpole_beats_random():
    env = discretize(make("CartPole-v1"), bins=[1, 4, 8, 8], **CARTPOLE_BOUNDS)
    result = qlearn.train(env=env, algo="q-learning", episodes=1500, seeds=2, alpha=0.2, gamma=0.99, epsilon=0.5,
                          epsilon_decay=0.995, epsilon_min=0.02, eval_episodes=0)
    frame = result.metrics_frame()
    last = frame[frame["episode"] >= 1400].groupby("seed")["return"].mean()
    report = qlearn.evaluate(result, episodes=50)
    random_return = report["random"]["mean_return"]
    assert 15 < random_return < 30 and report["random"]["exact"] is False  # ~22 for CartPole
    assert (last > 2 * random_return).all(), last
    assert report["optimal"] is None and report["exact_mean_return"] is None and report["mean_return"] > random_return
    with pytest.raises(QlearnError, match="no transition table"):
        qlearn.optimal(env)
