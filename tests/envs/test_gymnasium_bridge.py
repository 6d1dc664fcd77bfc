"""to_gymnasium: a real gymnasium.Env that passes check_env and renders like Gymnasium."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from qlearn.envs import make, to_gymnasium
from qlearn.errors import QlearnError


@pytest.mark.parametrize("env_id, kwargs", [("Taxi-v4", {"fickle_passenger": True}), ("FrozenLake-v1", {}), ("CliffWalking-v1", {})])
def test_check_env_passes(env_id, kwargs, recwarn):
    check_env(to_gymnasium(make(env_id, **kwargs), render_mode="ansi").unwrapped)
    assert not [w for w in recwarn if "WARN" in str(w.message)]


@pytest.mark.parametrize("env_id", ["Taxi-v4", "FrozenLake8x8-v1", "CliffWalking-v1"])
def test_ansi_render_equals_gymnasium(env_id):
    env = to_gymnasium(make(env_id), render_mode="ansi", seed=5)
    reference = gymnasium.make(env_id, render_mode="ansi").unwrapped
    reference.reset(seed=0)
    obs, _ = env.reset()
    reference.s, reference.lastaction = obs, None
    assert env.render() == reference.render()
    for action in [0, 1, 2, 3, 2, 1]:
        obs, *_ = env.step(action)
        reference.s, reference.lastaction = obs, action
        assert env.render() == reference.render()


def test_episode_end_shows_the_final_observation():
    env = to_gymnasium(make("FrozenLake-v1", is_slippery=False), seed=0)
    obs, _ = env.reset()
    for action in [1, 1, 2, 2, 1, 2]:  # down, down, right, right, down, right: the goal
        obs, reward, terminated, truncated, info = env.step(action)
    assert (obs, reward, terminated, truncated, info["success"]) == (15, 1.0, True, False, True)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    assert env.reset()[0] == 0


def test_taxi_action_mask_is_for_the_returned_observation():
    gym_taxi = gymnasium.make("Taxi-v4").unwrapped
    env = to_gymnasium(make("Taxi-v4", max_episode_steps=3), seed=1)
    obs, info = env.reset()
    for _ in range(3):
        assert (info["action_mask"] == gym_taxi.action_mask(obs)).all()
        obs, reward, terminated, truncated, info = env.step(0)
    assert truncated and (info["action_mask"] == gym_taxi.action_mask(obs)).all()
    assert isinstance(info["action_mask"], np.ndarray) and info["action_mask"].dtype == np.int8


@pytest.mark.parametrize("env_id, kwargs", [("CartPole-v1", {"max_episode_steps": 50}), ("Pendulum-v1", {"g": 9.81}),
                                            ("MountainCar-v0", {}), ("Acrobot-v1", {})])
def test_classic_control_becomes_gymnasiums_own_env(env_id, kwargs):
    env = to_gymnasium(make(env_id, **kwargs), seed=4)
    reference = gymnasium.make(env_id, **kwargs)
    assert env.spec.id == env_id and env.spec.max_episode_steps == reference.spec.max_episode_steps
    assert env.spec.kwargs == reference.spec.kwargs
    reference.unwrapped.np_random = np.random.default_rng(4)
    np.testing.assert_array_equal(env.reset()[0], reference.reset()[0])


def test_reset_seed_is_reproducible_and_rgb_renders():
    env = to_gymnasium(make("Taxi-v4"), render_mode="rgb_array")
    assert env.reset(seed=3)[0] == env.reset(seed=3)[0]
    assert env.render().shape == (456, 536, 3)
    env.close()


def test_bad_input():
    with pytest.raises(QlearnError, match="native env"):
        to_gymnasium(make("Blackjack-v1"))
    with pytest.raises(QlearnError, match="params"):
        to_gymnasium(make("CartPole-v1"), params=make("CartPole-v1").default_params)
    with pytest.raises(QlearnError, match="render_mode"):
        to_gymnasium(make("Taxi-v4"), render_mode="human")
    env = to_gymnasium(make("Taxi-v4"), seed=0)
    env.reset()
    with pytest.raises(QlearnError, match="action"):
        env.step(6)
