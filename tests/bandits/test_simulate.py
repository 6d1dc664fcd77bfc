"""Regret behaves as theory says: sub-linear for UCB1 and Thompson, near the Lai-Robbins bound."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from qlearn.bandits import arms, knapsack, regret, simulate, strategies
from qlearn.errors import QlearnError

EASY = [0.2, 0.5, 0.6]
REFERENCE = [0.10, 0.11, 0.12, 0.09, 0.105]


@pytest.mark.parametrize("strategy", [strategies.ucb1(), strategies.thompson()], ids=["ucb1", "thompson"])
def test_regret_grows_sublinearly(strategy):
    result = simulate.bernoulli(EASY, strategy, 4000, 200, jax.random.key(0))
    curve = result.regret_curve
    at_t, at_4t = curve[999], curve[3999]
    assert at_4t / 4000 < at_t / 1000  # regret(T) / T falls
    assert at_4t < 0.6 * 4 * at_t  # well below linear growth
    assert result.optimal_action_rate_last100 > 0.85


def test_thompson_close_to_lai_robbins():
    horizon = 20_000
    result = simulate.bernoulli(EASY, strategies.thompson(), horizon, 200, jax.random.key(1))
    bound = regret.lai_robbins(EASY, horizon)
    assert result.lai_robbins_bound == pytest.approx(bound)
    assert result.pseudo_regret.mean() < 3 * bound  # within a small factor (never assert >= bound)


def test_lai_robbins_by_hand():
    kl = 0.5 * np.log(0.5 / 0.6) + 0.5 * np.log(0.5 / 0.4)
    assert regret.lai_robbins([0.5, 0.6], 100) == pytest.approx(0.1 / kl * np.log(100))
    assert regret.lai_robbins([0.0, 1.0], 100, "gaussian", std=1.0) == pytest.approx(2 * np.log(100))
    assert regret.lai_robbins(None, 100) is None
    assert regret.bandit_bound(arms.sutton_barto(), 100) is None


def test_regret_helpers():
    means = np.array([0.1, 0.3])
    arms_pulled = np.array([0, 1, 0])
    np.testing.assert_allclose(regret.cumulative(means, arms_pulled), [0.2, 0.2, 0.4], rtol=1e-6)
    assert float(regret.optimal_fraction(means, arms_pulled)) == pytest.approx(1 / 3)
    assert float(regret.clicks_lost(means, np.array([1.0, 0.0, 0.0]))) == pytest.approx(-0.1)


def test_reference_instance_thompson_loses_about_170_clicks():
    result = simulate.bernoulli(REFERENCE, strategies.thompson(), 100_000, 40, jax.random.key(2))
    assert 100 < result.pseudo_regret.mean() < 300
    assert result.total_reward.shape == (40,) and result.regret_curve.shape == (100_000,)


def test_sutton_barto_testbed():
    bandit = arms.sutton_barto()
    means = np.asarray(jax.vmap(bandit.reset)(jax.random.split(jax.random.key(0), 2000)).means)
    assert abs(means.mean()) < 0.03 and means.std() == pytest.approx(1.0, abs=0.03)
    # Sutton & Barto figure 2.2: epsilon 0.1 reaches about 1.3-1.4 average reward by step 1000
    result = simulate.testbed(strategies.epsilon_greedy(0.1), 1000, 200, jax.random.key(3))
    assert 1.2 < result.mean_reward_last100 < 1.5
    greedy = simulate.testbed(strategies.greedy(), 1000, 200, jax.random.key(3))
    assert greedy.mean_reward_last100 < result.mean_reward_last100


def test_drifting_and_table_bandits():
    drifting = arms.drifting(arms.bernoulli([0.5, 0.5]), 0.01)
    result = simulate.run(drifting, strategies.sliding_window_ucb(200), 500, 20, jax.random.key(0))
    assert result.lai_robbins_bound is None and result.total_reward.shape == (20,)
    import pandas as pd
    frame = pd.DataFrame({"ad_a": [0, 0, 1, 0] * 50, "ad_b": [1, 1, 1, 0] * 50})
    replay = simulate.run(arms.from_table(frame), strategies.ucb1(), 200, 4, jax.random.key(0))
    assert replay.total_reward.mean() > 0.6 * 200


def test_bad_sizes_and_rates():
    with pytest.raises(QlearnError, match="horizon"):
        simulate.bernoulli(EASY, strategies.ucb1(), 0, 10, jax.random.key(0))
    with pytest.raises(QlearnError, match="runs"):
        simulate.bernoulli(EASY, strategies.ucb1(), 10, 0, jax.random.key(0))
    with pytest.raises(QlearnError, match="outside \\[0, 1\\]"):
        arms.bernoulli([0.1, -0.2])
    with pytest.raises(QlearnError, match="Gaussian|gaussian"):
        simulate.testbed(strategies.thompson(), 10, 2, jax.random.key(0))


def test_knapsack_stops_at_budget_and_budget_aware_wins():
    rates, costs = [0.10, 0.12, 0.09], [1.0, 2.0, 0.5]
    blind = knapsack.simulate(rates, costs, 2000.0, strategies.thompson(), 40, jax.random.key(0))
    aware = knapsack.simulate(rates, costs, 2000.0, knapsack.thompson_per_cost(costs), 40, jax.random.key(0))
    for result in (blind, aware):
        assert (result.spent <= 2000.0 + 1e-3).all() and (result.spent > 2000.0 - 2.0 - 1e-3).all()
    assert aware.clicks_per_budget > blind.clicks_per_budget
    assert aware.clicks.mean() < 1.1 * aware.oracle_clicks
    with pytest.raises(QlearnError, match="budget"):
        knapsack.simulate(rates, costs, 0.0, strategies.thompson(), 4, jax.random.key(0))


def test_regret_ci_is_the_normal_interval_of_the_mean():
    # [1, 2, 3, 4]: mean 2.5, sample sd sqrt(5/3); the 95% half-width is 1.959964 * sd / 2.
    low, high = simulate.regret_ci(np.array([1.0, 2.0, 3.0, 4.0]))
    half = 1.959963984540054 * np.sqrt(5 / 3) / 2
    assert low == pytest.approx(2.5 - half, rel=1e-12) and high == pytest.approx(2.5 + half, rel=1e-12)
    assert simulate.regret_ci(np.array([7.0])) == (7.0, 7.0)  # one run: no spread to estimate
