"""Each strategy's update and index against numbers worked out by hand."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats as st

from qlearn.bandits import _sampling, strategies
from qlearn.errors import QlearnError


def feed(strategy, pulls, n_arms=3):
    state = strategy.init(n_arms)
    for arm, reward in pulls:
        state = strategy.update(state, jnp.int32(arm), jnp.float32(reward))
    return state


PULLS = [(0, 1), (0, 0), (1, 1), (0, 1), (2, 0)]  # arm 0: 2/3 clicks, arm 1: 1/1, arm 2: 0/1


def test_sample_average_counts_and_means():
    state = feed(strategies.greedy(), PULLS)
    np.testing.assert_allclose(state.counts, [3, 1, 1])
    np.testing.assert_allclose(state.sums, [2, 1, 0])
    np.testing.assert_allclose(state.values, [2 / 3, 1, 0], rtol=1e-6)


def test_thompson_posterior_is_beta_of_clicks_and_misses():
    state = feed(strategies.thompson(), PULLS)
    a, b = strategies._beta_posterior(state)
    np.testing.assert_allclose(a, [3, 2, 1])  # 1 + clicks
    np.testing.assert_allclose(b, [2, 1, 2])  # 1 + misses


def test_gaussian_thompson_posterior():
    state = feed(strategies.thompson_gaussian(noise_std=2.0, prior_mean=1.0, prior_std=1.0), [(0, 3.0), (0, 5.0)])
    mean, std = strategies._gaussian_posterior(state)
    precision = 1 / 1 + 2 / 4  # prior precision + n / noise variance
    assert float(mean[0]) == pytest.approx((1.0 / 1 + 8.0 / 4) / precision)
    assert float(std[0]) == pytest.approx(1 / math.sqrt(precision))
    assert float(mean[1]) == pytest.approx(1.0)


def test_ucb_index_untried_first_then_q_plus_bonus():
    state = feed(strategies.ucb(2.0), PULLS[:2])
    index = strategies.ucb_index(state, 2)
    assert float(index[0]) == pytest.approx(0.5 + 2 * math.sqrt(math.log(2) / 2))
    assert np.isinf(index[1]) and np.isinf(index[2])
    assert int(strategies.ucb(2.0).select(state, jax.random.key(0), 2)) in (1, 2)
    assert float(strategies.ucb1().init(2).params["c"]) == pytest.approx(math.sqrt(2))


def test_kl_ucb_index_solves_the_kl_equation():
    state = feed(strategies.kl_ucb(), PULLS)
    index = np.asarray(strategies.kl_ucb_index(state, 5))
    level = math.log(5) / 3
    q = index[0]
    assert strategies.bernoulli_kl(jnp.float32(2 / 3), jnp.float32(q)) == pytest.approx(level, rel=1e-3)


def test_bayes_ucb_is_the_beta_quantile():
    state = feed(strategies.bayes_ucb(), PULLS)
    index = np.asarray(strategies.bayes_ucb_index(state, 9))
    np.testing.assert_allclose(index, st.beta([3, 2, 1], [2, 1, 2]).ppf(0.9), atol=2e-4)


def test_epsilon_greedy_probs_and_decay():
    state = feed(strategies.epsilon_greedy(0.3), PULLS)
    np.testing.assert_allclose(strategies.epsilon_greedy(0.3).probs(state, 5, None), [0.1, 0.8, 0.1], rtol=1e-6)
    decaying = strategies.epsilon_greedy(1.0, decay=0.5, min_epsilon=0.1)
    s = decaying.init(3)
    assert float(strategies._epsilon_at(s, 1)) == pytest.approx(0.5)
    assert float(strategies._epsilon_at(s, 10)) == pytest.approx(0.1)


def test_softmax_probs():
    state = feed(strategies.softmax(0.5), PULLS)
    expected = np.exp(np.array([2 / 3, 1, 0]) / 0.5)
    np.testing.assert_allclose(strategies.softmax(0.5).probs(state, 5, None), expected / expected.sum(), rtol=1e-5)


def test_optimistic_constant_step():
    state = feed(strategies.optimistic(5.0, 0.1), [(0, 1.0)])
    assert float(state.values[0]) == pytest.approx(5 + 0.1 * (1 - 5))
    assert float(state.values[1]) == 5.0


def test_discounted_counts():
    state = feed(strategies.discounted_thompson(0.5), [(0, 1), (1, 0)])
    np.testing.assert_allclose(state.counts, [0.5, 1, 0])
    np.testing.assert_allclose(state.sums, [0.5, 0, 0])


def test_sliding_window_forgets():
    strategy = strategies.sliding_window_ucb(window=2)
    state = feed(strategy, [(0, 1), (1, 1), (2, 0)])
    np.testing.assert_allclose(state.counts, [0, 1, 1])
    np.testing.assert_allclose(state.sums, [0, 1, 0])


def test_thompson_probs_monte_carlo_matches_exact_two_arm():
    state = feed(strategies.thompson(), [(0, 1), (0, 1), (1, 0)], n_arms=2)
    probs = np.asarray(strategies.thompson().probs(state, 3, jax.random.key(0)))
    # P(X > Y) for X ~ Beta(3, 1), Y ~ Beta(1, 2): integral of 3x^2 (1 - (1-x)^2) dx = 0.9
    assert probs[0] == pytest.approx(0.9, abs=0.03)


def test_beta_sampler_matches_scipy():
    a = jnp.array([1.0, 2.0, 30.0]); b = jnp.array([1.0, 9.0, 300.0]); n = 20000
    bits = jax.random.bits(jax.random.key(3), (4, n, 3), jnp.uint32)
    draws = np.asarray(_sampling.beta(jnp.broadcast_to(a, (n, 3)), jnp.broadcast_to(b, (n, 3)), bits, jax.random.key(4)))
    for i in range(3):
        assert st.kstest(draws[:, i], st.beta(float(a[i]), float(b[i])).cdf).pvalue > 1e-3


@pytest.mark.parametrize("candidates", [1, 2])
def test_beta_sampler_rbg_bits_and_small_shapes_match_scipy(candidates):
    # The RngBitGenerator bits that batch_select uses, K candidates per draw, shapes below 1 lifted.
    a = jnp.array([0.3, 1.0, 0.7, 4.0, 50.0]); b = jnp.array([0.5, 1.0, 3.0, 0.9, 500.0]); n = 20000
    bits = _sampling.bits(jax.random.key(5), (4 * candidates + 2, n, 5))
    draws = np.asarray(_sampling.beta_small_shapes(jnp.broadcast_to(a, (n, 5)), jnp.broadcast_to(b, (n, 5)), bits,
                                                   jax.random.key(6)))
    for i in range(5):
        assert st.kstest(draws[:, i], st.beta(float(a[i]), float(b[i])).cdf).pvalue > 1e-3
    big = np.asarray(_sampling.beta(jnp.broadcast_to(a[1:2] + 1, (n, 1)), jnp.broadcast_to(b[1:2], (n, 1)),
                                    bits[:4 * candidates, :, :1], jax.random.key(7)))
    assert st.kstest(big[:, 0], st.beta(2.0, 1.0).cdf).pvalue > 1e-3


@pytest.mark.parametrize("a, b", [(1.0, 1.0), (1.0, 7.0), (2.5, 1.0), (6.0, 95.0), (0.2, 0.4), (0.5, 12.0),
                                  (3000.0, 7000.0)])
def test_beta_sampler_moments_and_ks_under_heavy_retries(a, b):
    # 40,000 draws in one batch: at shape 1 about 2,000 candidates are rejected, far more than the
    # retry pool, so the retry loop runs for many rounds; the draws must still be exact.
    n = 40000
    bits = _sampling.bits(jax.random.key(11), (6, n))
    sampler = jax.jit(_sampling.beta_small_shapes)
    draws = np.asarray(sampler(jnp.full(n, a), jnp.full(n, b), bits, jax.random.key(12)), np.float64)
    assert np.all((draws >= 0) & (draws <= 1))
    target = st.beta(a, b)
    assert st.kstest(draws, target.cdf).pvalue > 1e-3
    assert abs(draws.mean() - target.mean()) < 5 * target.std() / np.sqrt(n)
    assert draws.var() == pytest.approx(target.var(), rel=0.05)


def test_gamma_sampler_matches_scipy():
    shapes = jnp.array([1.0, 1.7, 5.0, 40.0]); n = 20000
    key_z, key_u = jax.random.split(jax.random.key(13))
    z = jax.random.normal(key_z, (n, 4)); u = jax.random.uniform(key_u, (n, 4))
    draws = np.asarray(_sampling.gamma(jnp.broadcast_to(shapes, (n, 4)), z, u, jax.random.key(14)))
    for i in range(4):
        assert st.kstest(draws[:, i], st.gamma(float(shapes[i])).cdf).pvalue > 1e-3


def test_philox_uniforms_are_uniform():
    draws = np.asarray(_sampling.uniform(jax.random.key(15), (50000,)), np.float64)
    assert draws.min() >= 0 and draws.max() < 1
    assert st.kstest(draws, "uniform").pvalue > 1e-3


def test_inverse_cdf_normals_are_standard_normal_and_symmetric():
    u = _sampling.uniform(jax.random.key(16), (50000,))
    draws = np.asarray(_sampling.normal_from_uniform(u), np.float64)
    assert st.kstest(draws, "norm").pvalue > 1e-3
    # every 23-bit uniform maps inside the open interval: the extremes are finite and mirror each other
    grid = jnp.arange(2**23, dtype=jnp.float32) * 2.0**-23
    z = np.asarray(_sampling.normal_from_uniform(grid))
    assert np.all(np.isfinite(z)) and 5.0 < z.max() < 6.0
    # mirrored uniforms give opposite normals; one grid step (2**-23) off would move z by 3e-7 near 0
    np.testing.assert_allclose(z, -z[::-1], rtol=1e-6, atol=1e-7)


def test_parse_spellings_and_errors():
    assert strategies.parse("epsilon-greedy:0.2").name == "epsilon-greedy:0.2"
    assert float(strategies.parse("epsilon-greedy").init(2).params["epsilon"]) == pytest.approx(0.1)
    assert float(strategies.parse("ucb:3").init(2).params["c"]) == 3
    assert float(strategies.parse("softmax:0.2").init(2).params["tau"]) == pytest.approx(0.2)
    with pytest.raises(QlearnError, match="known strategies"):
        strategies.parse("thompsn")
    with pytest.raises(QlearnError, match="not a number"):
        strategies.parse("ucb:x")
    with pytest.raises(QlearnError, match="in \\[0, 1\\]"):
        strategies.parse("epsilon-greedy:1.5")


def test_hyperparameters_vmap():
    strategy = strategies.epsilon_greedy(0.1)
    states = jax.vmap(lambda eps: strategy.init(3).replace(params={**strategy.init(3).params, "epsilon": eps}))(
        jnp.array([0.0, 0.3, 0.9]))
    probs = jax.vmap(lambda s: strategy.probs(s, 0, None))(states)
    np.testing.assert_allclose(probs[:, 0], [1 / 3, 1 / 3, 1 / 3], rtol=1e-5)  # all ties
