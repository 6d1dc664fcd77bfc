"""A user's own toy-text env, compiled from its `P` table (`qlearn.make(env)`, `module:Id`,
`tabular_env`): against the env's own step, a table that lies, and a hand-solved optimum."""

from __future__ import annotations

import logging
import re

import gymnasium
import jax
import numpy as np
import pytest

import own_envs  # registers WindyGridworld-v0, LyingGridworld-v0, TwoChoices-v0
import qlearn
from qlearn.envs import HostEnv, TabularEnv, tabular_env
from qlearn.errors import QlearnError


def test_a_p_table_env_steps_as_its_own_step():
    env = qlearn.make("own_envs:WindyGridworld-v0")
    assert isinstance(env, TabularEnv) and not getattr(env, "is_host", False)
    assert env.spec.id == "own_envs:WindyGridworld-v0" and env.spec.max_steps == 200
    assert (env.spec.n_states, env.spec.n_actions) == (70, 4)
    gym_env = gymnasium.make("WindyGridworld-v0")
    step = jax.jit(env.step_with_noise)
    rng = np.random.default_rng(0)
    obs, state = env.reset(jax.random.key(0))
    gym_obs, _ = gym_env.reset(seed=0)
    assert int(obs) == gym_obs
    for _ in range(600):
        action = int(rng.integers(4))
        obs, state, reward, terminated, truncated, info = step(rng.random(env.noise_size).astype(np.float32), state, action,
                                                               env.default_params)
        gym_obs, gym_reward, gym_terminated, gym_truncated, _ = gym_env.step(action)
        assert (int(info["final_observation"]), float(reward), bool(terminated), bool(truncated)) == \
            (gym_obs, gym_reward, gym_terminated, gym_truncated)
        assert bool(info["success"]) == gym_terminated, "success: reaching the goal, the one ending"
        if gym_terminated or gym_truncated:
            gym_obs, _ = gym_env.reset()
            assert int(obs) == gym_obs


def test_a_table_that_lies_names_the_first_difference_and_trains_on_the_host(caplog):
    with caplog.at_level(logging.WARNING, logger="qlearn"):
        env = qlearn.make("own_envs:LyingGridworld-v0")
    assert isinstance(env, HostEnv) and env.spec.id == "own_envs:LyingGridworld-v0"
    [notice] = [r.getMessage() for r in caplog.records]
    state, action = (int(v) for v in re.search(r"P\[(\d+)\]\[(\d+)\]", notice).groups())
    assert state % own_envs.COLS == 6, "the wind the table forgot is in column 6"
    still_air = own_envs.WIND[:6] + [0] + own_envs.WIND[7:]
    assert own_envs.windy_move(state, action) != own_envs.windy_move(state, action, still_air)
    assert "trains through the host loop" in notice and notice.count(". ") == 0


def test_the_optimum_of_a_hand_solved_mdp():
    env = qlearn.make(own_envs.TwoChoices())  # an env object: its start state sampled from its reset
    assert isinstance(env, TabularEnv)
    solution = qlearn.optimal(env, gamma=0.9)
    np.testing.assert_allclose(solution.v[:2], [4.5, 5.0], atol=1e-6)
    assert int(solution.policy[0]) == 1, "waiting for the gamble (4.5) beats the sure 1"
    np.testing.assert_array_equal(np.asarray(env.transition_table().success)[1, :, :2], [[True, False]] * 2)
    windy = qlearn.optimal("own_envs:WindyGridworld-v0", gamma=1.0)
    assert windy.mean_return == pytest.approx(-15.0), "Sutton and Barto: 15 steps on the shortest path"


def test_tabular_env_from_a_bare_table_and_its_refusals():
    P = own_envs.TwoChoices().P
    env = tabular_env(P, [1.0, 0.0, 0.0], max_steps=10, env_id="two")
    assert env.spec.n_states == 3 and env.spec.max_steps == 10
    assert qlearn.optimal(env, gamma=0.9).v[0] == pytest.approx(4.5)
    bad = {**P, 1: {0: [(0.5, 2, 10.0, True)], 1: P[1][1]}}
    with pytest.raises(QlearnError, match=r"P\[1\]\[0\] has probabilities \[0.5\], which do not sum to 1"):
        tabular_env(bad, [1.0, 0.0, 0.0])
    with pytest.raises(QlearnError, match="leads to state 7"):
        tabular_env({**P, 0: {0: [(1.0, 7, 0.0, True)], 1: P[0][1]}}, [1.0, 0.0, 0.0])
    with pytest.raises(QlearnError, match="start distribution"):
        tabular_env(P, [0.5, 0.0, 0.0])


@pytest.mark.parametrize("name, phrase", [
    ("no_such_package.envs:Windy-v0", "importing the module 'no_such_package.envs' failed"),
    ("own_envs:WindyGridwold-v0", "registers no env 'WindyGridwold-v0'"),
])
def test_a_bad_module_or_id_is_one_sentence(name, phrase):
    with pytest.raises(QlearnError, match=phrase) as refused:
        qlearn.make(name)
    assert str(refused.value).count(". ") == 0 and "\n" not in str(refused.value)


def test_a_p_that_is_no_table_falls_back_to_the_host_loop(caplog):
    gym_env = own_envs.TwoChoices()
    gym_env.P = {0: "not a table"}
    with caplog.at_level(logging.WARNING, logger="qlearn"):
        env = qlearn.make(gym_env)
    assert isinstance(env, HostEnv)
    assert "has 1 states in P but 3 observations" in caplog.records[0].getMessage()
