"""PQN's lambda-returns and the distributional DQNs' losses against hand computations, and the
one-sentence refusals of the combinations they do not define (issue 21)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from qlearn.agents.distributional import c51_projection, quantile_huber_loss
from qlearn.agents.dqn_config import DQNConfig, validate_dqn
from qlearn.agents.pqn import lambda_returns
from qlearn.agents.pqn_config import PQNConfig, check_given, validate_pqn
from qlearn.errors import QlearnError


# -- C51 -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("reward, discount, expected", [
    # Tz = 0.5 + 0.5 z = [0.5, 1, 1.5]: the first atom's 0.2 splits evenly over z0 and z1, the
    # middle one's 0.5 lands on z1, the last one's 0.3 splits evenly over z1 and z2.
    (0.5, 0.5, [0.1, 0.1 + 0.5 + 0.15, 0.15]),
    # A terminal step (discount 0): all mass at r = 2.5, clipped to v_max = 2.
    (2.5, 0.0, [0.0, 0.0, 1.0]),
    # Tz = -1 + z = [-1, 0, 1]: the first is clipped to v_min and joins the second on z0.
    (-1.0, 1.0, [0.2 + 0.5, 0.3, 0.0]),
])
def test_c51_projects_a_three_atom_distribution_as_by_hand(reward, discount, expected):
    support = jnp.float32([0.0, 1.0, 2.0])
    next_probs = jnp.float32([[0.2, 0.5, 0.3]])
    projected = c51_projection(jnp.float32([reward]), jnp.float32([discount]), next_probs, support)
    np.testing.assert_allclose(np.asarray(projected)[0], expected, atol=1e-6)


# -- QR-DQN --------------------------------------------------------------------------------------
def test_the_quantile_huber_loss_matches_a_hand_computation():
    # Two quantiles (tau = 1/4, 3/4). Sample 1: theta = [0, 1], T theta = [0.5, 3]; u_ij = T_j -
    # theta_i is [[0.5, 3], [-0.5, 2]], huber(u) [[0.125, 2.5], [0.125, 1.5]]; weights
    # |tau_i - 1{u < 0}| [[1/4, 1/4], [1/4, 3/4]]; sum_i mean_j = (0.03125 + 0.625) / 2 +
    # (0.03125 + 1.125) / 2 = 0.90625. Sample 2 is exact (loss 0); its other action is not taken.
    quantiles = jnp.float32([[[0.0, 1.0], [9.0, 9.0]], [[7.0, 7.0], [1.0, 1.0]]])  # [B, A, N]
    action = jnp.int32([0, 1])
    target = jnp.float32([[0.5, 3.0], [1.0, 1.0]])
    loss, error = quantile_huber_loss(quantiles, action, target)
    assert float(loss) == pytest.approx(0.90625 / 2)
    np.testing.assert_allclose(np.asarray(error), [1.75 - 0.5, 0.0])
    weighted, _ = quantile_huber_loss(quantiles, action, target, weights=jnp.float32([2.0, 1.0]))
    assert float(weighted) == pytest.approx(0.90625)


# -- PQN's lambda-returns ------------------------------------------------------------------------
def numpy_lambda_returns(reward, terminated, truncated, next_value, gamma, lam):
    """The textbook backward loop, one env at a time."""
    steps, envs = reward.shape
    out = np.zeros_like(reward)
    for e in range(envs):
        later = None
        for t in reversed(range(steps)):
            ended = terminated[t, e] or truncated[t, e] or t == steps - 1
            bootstrap = next_value[t, e] if ended else (1 - lam) * next_value[t, e] + lam * later
            out[t, e] = reward[t, e] + (0.0 if terminated[t, e] else gamma * bootstrap)
            later = out[t, e]
    return out


def test_lambda_returns_match_a_backward_loop_with_episode_ends_inside_the_rollout():
    rng = np.random.default_rng(0)
    steps, envs, gamma, lam = 9, 4, 0.9, 0.7
    reward = rng.normal(size=(steps, envs)).astype(np.float32)
    next_value = rng.normal(size=(steps, envs)).astype(np.float32)
    terminated = np.zeros((steps, envs), bool)
    truncated = np.zeros((steps, envs), bool)
    terminated[[2, 5], 0] = True  # two episodes end inside env 0's rollout
    truncated[4, 1] = True  # a time limit: bootstraps, but the next step is another episode
    terminated[steps - 1, 2] = True  # at the rollout's last step
    continues = ~(terminated | truncated) & (np.arange(steps)[:, None] < steps - 1)
    got = lambda_returns(jnp.asarray(reward), jnp.asarray(terminated), jnp.asarray(continues),
                         jnp.asarray(next_value), gamma, lam)
    np.testing.assert_allclose(np.asarray(got), numpy_lambda_returns(reward, terminated, truncated, next_value,
                                                                     gamma, lam), rtol=1e-5, atol=1e-6)


def test_lambda_zero_is_the_one_step_target_and_lambda_one_the_return_to_the_rollout_end():
    reward, value = jnp.float32([[1.0], [2.0], [3.0]]), jnp.float32([[10.0], [20.0], [30.0]])
    never = jnp.zeros((3, 1), bool)
    continues = jnp.array([[True], [True], [False]])
    one_step = lambda_returns(reward, never, continues, value, 0.5, 0.0)
    np.testing.assert_allclose(np.asarray(one_step)[:, 0], [1 + 0.5 * 10, 2 + 0.5 * 20, 3 + 0.5 * 30])
    monte_carlo = lambda_returns(reward, never, continues, value, 0.5, 1.0)
    np.testing.assert_allclose(np.asarray(monte_carlo)[:, 0], [1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 30,
                                                               2 + 0.5 * 3 + 0.25 * 30, 3 + 0.5 * 30])


# -- refusals, one sentence each -----------------------------------------------------------------
def one_sentence(error) -> str:
    text = str(error.value)
    assert text.count(". ") == 0 and text.endswith("."), text
    return text


@pytest.mark.parametrize("fields, words", [
    ({"distributional": "qr", "double": True}, "--double does not compose with --distributional qr"),
    ({"distributional": "qr", "dueling": True}, "--dueling does not compose with --distributional qr"),
    ({"distributional": "qr", "prioritized": True}, "--per does not compose with --distributional qr"),
    ({"distributional": "c51", "loss": "mse"}, "--loss does not apply to --distributional c51"),
    ({"distributional": "c51", "v_min": 5.0, "v_max": 5.0}, "v_min 5.0 must be below v_max 5.0"),
    ({"distributional": "c51", "atoms": 1}, "atoms must be a whole number >= 2"),
    ({"distributional": "c52"}, "Unknown distributional 'c52'"),
])
def test_a_distributional_dqn_refuses_what_its_paper_does_not_define(fields, words):
    with pytest.raises(QlearnError) as error:
        validate_dqn(DQNConfig(**fields))
    assert words in one_sentence(error)


def test_c51_composes_with_double_dueling_n_step_and_per_as_rainbow():
    validate_dqn(DQNConfig(distributional="c51", double=True, dueling=True, n_step=3, prioritized=True))


@pytest.mark.parametrize("algo, given, words", [
    ("dqn", {"distributional": "c51", "loss": "huber"}, "--loss does not apply to --distributional c51"),
    ("pqn", {"buffer_size": 50_000}, "--buffer-size does not apply to --algo pqn"),
    ("pqn", {"double": False}, "--double does not apply to --algo pqn"),
    ("dqn", {"td_lambda": 0.9}, "--td-lambda apply to --algo pqn only"),
])
def test_an_option_given_where_it_does_not_apply_is_one_sentence(algo, given, words):
    with pytest.raises(QlearnError) as error:
        check_given(algo, given)
    assert words in one_sentence(error)


@pytest.mark.parametrize("fields, words", [
    ({"target_update": 500}, "--target-update does not apply to --algo pqn: pqn has no target network"),
    ({"replay": True}, "--replay does not apply to --algo pqn"),
    ({"minibatches": 7}, "--minibatches 7 does not divide the rollout of 2,048 transitions"),
    ({"td_lambda": 1.5}, "td_lambda must be in [0, 1]"),
])
def test_pqn_refuses_what_it_has_no_use_for(fields, words):
    with pytest.raises(QlearnError) as error:
        validate_pqn(PQNConfig(**fields))
    assert words in one_sentence(error)


def test_pqn_takes_epochs_times_minibatches_gradient_steps_and_round_trips_its_config():
    config = PQNConfig(epochs=3, minibatches=8)
    assert config.gradient_steps == 24 and config.minibatch_size == 64 * 32 // 8
    assert PQNConfig.from_dict(config.to_dict()) == config
    assert dataclasses.replace(config, epochs=2).gradient_steps == 16
    validate_pqn(config)  # the derived gradient_steps is not a DQN option the user set
