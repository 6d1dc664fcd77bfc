"""Issue 14's smaller ones on the envs and mdp side: FrozenLake's time limit lifts with None as
Taxi's does; `optimal(..., gamma=1)` attains its values instead of waiting for ever; a NaN,
infinite or negative Boltzmann temperature is refused."""

from __future__ import annotations

import numpy as np
import pytest

import qlearn
from qlearn import mdp
from qlearn.errors import QlearnError


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "FrozenLake8x8-v1", "Taxi-v4"])
def test_max_episode_steps_none_lifts_the_limit(env_id):
    assert qlearn.make(env_id, max_episode_steps=None).spec.max_steps is None
    assert qlearn.make(env_id, max_episode_steps=7).spec.max_steps == 7
    assert qlearn.make(env_id).spec.max_steps == {"FrozenLake-v1": 100, "FrozenLake8x8-v1": 200, "Taxi-v4": 200}[env_id]


def test_frozen_lake_made_directly_keeps_the_registered_limit_by_default():
    from qlearn.envs.frozen_lake import FrozenLake

    assert FrozenLake(desc=["SF", "HG"]).spec.max_steps == 200
    assert FrozenLake(max_episode_steps=None).spec.max_steps is None


def _min_expected_steps(table, q, sweeps=20_000):
    """Least expected episode length over the greedy actions of q, by value iteration on steps
    (independent of the policy iteration in mdp)."""
    probs = np.asarray(table.probs, np.float64)
    probs /= probs.sum(-1, keepdims=True)
    nxt, ended = np.asarray(table.next_state), np.asarray(table.terminated)
    greedy = q >= q.max(1, keepdims=True) - mdp.TIE_TOLERANCE
    steps = np.zeros(q.shape[0])
    for _ in range(sweeps):
        per_action = 1 + (probs * np.where(ended, 0.0, steps[nxt])).sum(-1)
        steps = np.where(greedy, per_action, np.inf).min(1)
    return steps


def test_frozen_lake_8x8_at_gamma_1_is_not_zero_and_matches_independent_computations():
    env = qlearn.make("FrozenLake8x8-v1")
    table = env.transition_table()
    solution = mdp.optimal(env, gamma=1.0)
    q, v = mdp.value_iteration(table, gamma=1.0)
    # Without a time limit the policy reaches the goal with probability v*(start) = 1 (value
    # iteration) and takes the least expected steps any tied policy can (value iteration on steps).
    unlimited = mdp.evaluate_policy(table, solution.policy, max_steps=None)
    start = int(np.argmax(np.asarray(table.initial)))
    assert unlimited.success_rate == pytest.approx(v[start], abs=1e-9) and v[start] == pytest.approx(1.0, abs=1e-9)
    assert unlimited.mean_length == pytest.approx(_min_expected_steps(table, q)[start], rel=1e-6)
    # Under the 200-step limit: well above 0, below the time-aware optimum (backward induction).
    assert 0.85 < solution.success_rate < solution.horizon_optimum
    assert solution.horizon_optimum == pytest.approx(mdp.horizon_optimum(table, 200))


def test_gamma_1_policy_played_in_gymnasium_succeeds_as_computed():
    import gymnasium

    policy = mdp.optimal("FrozenLake8x8-v1", gamma=1.0)
    env = gymnasium.make("FrozenLake8x8-v1")
    episodes, wins = 600, 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(int(policy.policy[obs]))
            done = terminated or truncated
        wins += reward > 0
    standard_error = np.sqrt(policy.success_rate * (1 - policy.success_rate) / episodes)
    assert abs(wins / episodes - policy.success_rate) < 4 * standard_error


def test_gamma_below_1_keeps_the_first_index_greedy_policy():
    table = qlearn.make("FrozenLake8x8-v1").transition_table()
    q, _ = mdp.value_iteration(table, gamma=0.99)
    solution = mdp.solve(table, 200, gamma=0.99)
    np.testing.assert_array_equal(solution.policy, mdp.greedy_policy(q, atol=mdp.TIE_TOLERANCE))


@pytest.mark.parametrize("temperature", [float("nan"), float("inf"), -1.0, 0.0])
def test_bad_boltzmann_temperatures_are_refused(temperature):
    from qlearn.agents.tabular import TabularAgent

    with pytest.raises(QlearnError, match="Boltzmann temperature"):
        TabularAgent(exploration="boltzmann", temperature=temperature)
    assert TabularAgent(exploration="boltzmann", temperature=0.5).temperature == 0.5
