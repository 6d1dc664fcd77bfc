"""No loop spins without progress: the Beta sampler's retry loop is bounded and ends at once for
shapes it can never accept, and Thompson sampling refuses rewards outside [0, 1] in a sentence."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from qlearn.bandits import _sampling, arms, offline, simulate, strategies
from qlearn.errors import QlearnError

from hang_guard import call_within


def negative_log(rows=1000, seed=0):
    rng = np.random.default_rng(seed)
    return pd.DataFrame({"x": rng.random(rows), "action": rng.integers(0, 3, rows), "propensity": 1 / 3,
                         "reward": -rng.integers(0, 2, rows)})


def test_beta_draws_with_impossible_shapes_are_nan_at_once():
    # a = 1 + sums with negative rewards falls below 0: no Gamma(a) exists and Marsaglia-Tsang
    # never accepts; the loop used to spin for ever on it.
    a = jnp.array([-3.0, 0.5, jnp.nan, 2.0])
    b = jnp.array([1.0, 1.0, 1.0, 3.0])
    draws = np.asarray(call_within(30, lambda: _sampling.draw_beta(jax.random.key(0), a, b, (1000,)))["value"])
    assert np.isnan(draws[:, :3]).all()  # 0.5 < 1 is outside the plain sampler's domain too
    assert np.isfinite(draws[:, 3]).all() and abs(draws[:, 3].mean() - 0.4) < 0.03  # Beta(2, 3) mean 2/5


def test_valid_beta_draws_are_unchanged_by_the_bound():
    # Beta(1, 1) is uniform: mean 1/2, variance 1/12; the bound is far above the rounds needed.
    draws = np.asarray(_sampling.draw_beta(jax.random.key(3), jnp.ones(10), jnp.ones(10), (20_000,)))
    assert np.isfinite(draws).all()
    assert abs(draws.mean() - 0.5) < 0.005 and abs(draws.var() - 1 / 12) < 0.002
    assert _sampling.max_retry_rounds(200_000) == 2 * 16 + 64  # a pool of 12,500 candidates a round
    assert _sampling.max_retry_rounds(1000) == 2 * 16 + 64  # a pool of 64 (POOL)


def test_thompson_offline_on_negative_rewards_is_a_sentence_not_a_hang():
    policy = offline.from_strategy(strategies.thompson(), name="thompson")
    outcome = call_within(30, offline.evaluate, negative_log(), {"thompson": policy}, jax.random.key(0), ["replay"])
    error = outcome.get("error")
    assert isinstance(error, QlearnError), outcome
    assert "rewards run from -1 to 0" in str(error) and "rescale" in str(error)


def test_rescaled_rewards_evaluate_and_strategies_for_any_reward_run():
    log = offline.validate_log(negative_log(300))
    rescaled = offline.rescale_rewards(log, -1, 0)
    np.testing.assert_array_equal(rescaled.rewards, log.rewards + 1)
    policy = offline.from_strategy(strategies.thompson(), name="thompson")
    started = time.perf_counter()
    result = offline.estimate(rescaled, policy, jax.random.key(0), ["replay"])
    assert time.perf_counter() - started < 30 and 0 <= result["replay"].value <= 1
    ucb = offline.estimate(log, offline.from_strategy(strategies.ucb1()), jax.random.key(0), ["replay"])
    assert -1 <= ucb["replay"].value <= 0
    with pytest.raises(QlearnError, match="outside the stated range"):
        offline.rescale_rewards(log, 0, 1)


def test_thompson_on_a_reward_table_outside_0_1_is_refused():
    table = arms.from_table(pd.DataFrame({"a": [-1.0, 0.0], "b": [0.0, 1.0]}))
    with pytest.raises(QlearnError, match="reward table holds values from -1 to 1"):
        simulate.run(table, strategies.thompson(), 10, 4, jax.random.key(0))


@pytest.mark.parametrize("spec", ["softmax:nan", "softmax:inf", "softmax:-1", "ucb:nan", "ucb:inf", "kl-ucb:nan",
                                  "bayes-ucb:inf", "epsilon-greedy:nan", "epsilon-decay:nan", "optimistic:inf",
                                  "optimistic:nan", "thompson-gaussian:nan", "thompson-gaussian:0", "sw-ucb:inf",
                                  "sw-ucb:nan", "sw-ucb:2.5", "discounted-thompson:nan"])
def test_nan_and_infinite_strategy_parameters_are_refused(spec):
    with pytest.raises(QlearnError) as caught:
        strategies.parse(spec)
    assert "\n" not in str(caught.value)


def test_nan_priors_and_contextual_parameters_are_refused():
    from qlearn.bandits import contextual

    for make in (lambda: strategies.thompson(float("nan")), lambda: strategies.thompson(1.0, float("inf")),
                 lambda: strategies.optimistic(5.0, float("nan")), lambda: contextual.linucb(float("nan")),
                 lambda: contextual.linear_thompson(float("inf")),
                 lambda: contextual.q_table_epsilon_greedy(0.1, float("nan"))):
        with pytest.raises(QlearnError, match="finite"):
            make()


@pytest.mark.parametrize("kwargs", [dict(baseline_rate=float("nan"), min_detectable_effect=0.01),
                                    dict(baseline_rate=0.1, min_detectable_effect=float("inf")),
                                    dict(baseline_rate=0.1, min_detectable_effect=float("nan")),
                                    dict(baseline_rate=0.1, min_detectable_effect=0.01, alpha=float("nan")),
                                    dict(baseline_rate=0.1, min_detectable_effect=0.01, power=float("inf")),
                                    dict(baseline_rate=0.1, min_detectable_effect=0.01, n_arms=float("inf")),
                                    dict(baseline_rate=0.1, min_detectable_effect=0.01, n_arms=float("nan"))])
def test_nan_and_infinite_plan_inputs_are_refused(kwargs):
    from qlearn.bandits import abtest

    with pytest.raises(QlearnError):
        abtest.plan(**kwargs)


def test_infinite_impressions_are_refused():
    from qlearn.bandits import abtest

    with pytest.raises(QlearnError, match="at least one impression"):
        abtest.analyse([1, 2], [10, float("inf")])
