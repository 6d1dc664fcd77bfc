"""observation_history: the index of (last K observations, last action), restarted every episode."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import qlearn
from qlearn.envs import observation_history, wrappers
from qlearn.errors import QlearnError


def test_the_index_is_the_last_k_observations_and_the_last_action():
    inner = qlearn.make("Copy-v0")
    env = observation_history(inner, k=2)
    dims = (7, 6, 21)  # an older slot: 6 observations + "before the episode"; the action slot: 20 + "none yet"
    assert env.spec.n_states == int(np.prod(dims))
    inner_step, step = jax.jit(inner.step_with_noise), jax.jit(env.step_with_noise)
    rng = np.random.default_rng(0)
    noise = rng.random(env.noise_size).astype(np.float32)
    inner_obs, inner_state = inner.reset_with_noise(noise, inner.default_params)
    obs, state = env.reset_with_noise(noise, env.default_params)
    history, last, episodes = [6, int(inner_obs)], 20, 0
    assert int(obs) == np.ravel_multi_index((*history, last), dims)
    while episodes < 6:
        action = int(rng.integers(20))
        noise = rng.random(env.noise_size).astype(np.float32)
        inner_obs, inner_state, _, terminated, truncated, inner_info = inner_step(noise, inner_state, action, inner.default_params)
        obs, state, _, _, _, info = step(noise, state, action, env.default_params)
        history, last = [history[1], int(inner_info["final_observation"])], action
        assert int(info["final_observation"]) == np.ravel_multi_index((*history, last), dims)
        if terminated or truncated:
            history, last, episodes = [6, int(inner_obs)], 20, episodes + 1
        assert int(obs) == np.ravel_multi_index((*history, last), dims)


def test_refusals_and_the_run_record():
    with pytest.raises(QlearnError, match="k=0 is not allowed"):
        observation_history(qlearn.make("Copy-v0"), k=0)
    with pytest.raises(QlearnError, match="discrete observations and actions"):
        observation_history(qlearn.make("CartPole-v1"), k=1)
    env = observation_history(qlearn.make("Reverse-v0"), k=3)
    rebuilt = wrappers.from_config(qlearn.make("Reverse-v0"), env.wrapper_config())
    assert rebuilt.spec == env.spec and env.spec.n_states == 4 * 4 * 3 * 9
    result = qlearn.train(env="Reverse-v0", wrappers=[env.wrapper_config()], episodes=30, seeds=2, epsilon=0.2)
    assert result.config.wrappers == [{"kind": "observation_history", "k": 3}]
    assert len(result.metrics_frame()) == 60
