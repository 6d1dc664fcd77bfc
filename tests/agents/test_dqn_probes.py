"""The Q-network and the DQN family learning on probe environments with known values (rejax style).

Every probe runs through the real compiled loop (`train(env=probe, algo=...)`). The Q-network of
chapter 5 (bias-free linear layer on one-hot states, plain SGD, MSE) is exactly tabular
Q-learning with alpha = learning rate, so it must match the tabular closed forms to float32
precision. A DQN (an MLP with Adam) only approximates, so it is held to a small absolute error,
far below what a wrong target would give (a terminal bootstrapped, a truncation not bootstrapped).
"""

import dataclasses

import flax.linen as nn
import jax
import numpy as np
import pytest

from qlearn.agents.dqn import DQNConfig
from qlearn.agents.dqn_config import q_network_config
from qlearn.errors import QlearnError
from qlearn.training import BLOCK_STEPS, train

from test_probe_learning import CHAIN, CHOICE, ONE_STEP, probe

# One state whose only action pays 1 and loops back; the episode is cut after 4 steps. Truncation
# is not termination: Q = 1 / (1 - gamma) = 2 at gamma 0.5. Treating the cut as terminal would
# learn a mixture of 1, 1.5, 1.75 and 1.875 (the returns left at each step) instead.
LOOP = probe("loop", {0: {0: [(1.0, 0, 1.0, False)]}}, [1.0], max_steps=4)


def q_tables(result) -> np.ndarray:
    """[L, S, A] the network's Q-values of every probe state, per lane."""
    return np.asarray(jax.vmap(result.agent.q_table)(result.agent_states))


def small_dqn(**fields) -> DQNConfig:
    """A DQN sized for probes: learns from the first transitions, small batches and buffer."""
    base = dict(hidden=(32,), learning_rate=3e-3, buffer_size=256, batch_size=16, learning_starts=16,
                train_frequency=1, gradient_steps=1, target_update=20)
    return DQNConfig(**{**base, **fields})


def test_q_network_equals_tabular_q_learning_one_step():
    # Q_n = 1 - (1 - lr)^n after n one-step episodes, as for a Q-table with alpha = lr.
    result = train(env=ONE_STEP, algo="q-network", episodes=50, seeds=3, gamma=0.9, epsilon=0.1,
                   chunk_steps=BLOCK_STEPS)
    np.testing.assert_allclose(q_tables(result)[:, 0, 0], 1 - 0.9**50, rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(result.agent_states.updates), 50)


def test_q_network_matches_tabular_q_learning_on_the_chain():
    common = dict(env=CHAIN, episodes=200, seeds=2, gamma=0.9, epsilon=0.1, chunk_steps=BLOCK_STEPS)
    network = q_tables(train(algo="q-network", **common))
    table = np.asarray(train(algo="q-learning", alpha=0.1, **common).agent_states.q)
    np.testing.assert_allclose(network, table, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(network[:, :, 0], [[0.9, 1.0]] * 2, rtol=1e-4)


@pytest.mark.parametrize("options", [
    {}, {"double": True}, {"dueling": True}, {"prioritized": True}, {"n_step": 2},
    {"tau": 0.05, "target_update": 1}, {"loss": "mse"}, {"num_envs": 4, "buffer_size": 512},
    {"replay": False, "learning_starts": 0, "target_update": 0},
], ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "plain")
def test_dqn_options_learn_the_chain_values(options):
    # Q(s0) = gamma * 1 = 0.9 whatever the parts; a terminal bootstrapped would drift above 1.
    result = train(env=CHAIN, algo="dqn", steps=3000, episodes=3000, seeds=2, gamma=0.9, epsilon=0.5,
                   dqn=small_dqn(**options), chunk_steps=BLOCK_STEPS)
    q = q_tables(result)[:, :, 0]
    np.testing.assert_allclose(q, [[0.9, 1.0]] * 2, atol=0.05)


def test_dqn_bootstraps_through_truncation_not_termination():
    result = train(env=LOOP, algo="dqn", steps=4000, episodes=4000, seeds=2, gamma=0.5, epsilon=0.0,
                   dqn=small_dqn(), chunk_steps=BLOCK_STEPS)
    np.testing.assert_allclose(q_tables(result)[:, 0, 0], 2.0, atol=0.05)


def test_dqn_learns_to_wait_for_the_larger_reward():
    result = train(env=CHOICE, algo="dqn", steps=4000, episodes=4000, seeds=2, gamma=0.9, epsilon=0.5,
                   dqn=small_dqn(double=True), chunk_steps=BLOCK_STEPS)
    q = q_tables(result)
    np.testing.assert_allclose(q[:, 0], [[1.0, 1.8]] * 2, atol=0.08)
    np.testing.assert_allclose(q[:, 1], [[2.0, 0.0]] * 2, atol=0.08)


def test_step_budget_is_kept_and_learning_waits_for_learning_starts():
    result = train(env=CHAIN, algo="dqn", steps=1000, episodes=5000, seeds=2, gamma=0.9,
                   dqn=small_dqn(learning_starts=400, train_frequency=4, gradient_steps=2), chunk_steps=BLOCK_STEPS)
    np.testing.assert_array_equal(np.asarray(result.agent_states.step), 1000)
    # Rounds of 4 steps: 150 rounds after step 400 (the round ending at 400 learns too), 2 updates each.
    np.testing.assert_array_equal(np.asarray(result.agent_states.updates), 2 * (1000 - 400) // 4 + 2)


@pytest.mark.parametrize("fields, phrase", [
    ({"batch_size": 64, "buffer_size": 32}, "larger than buffer_size"),
    ({"hidden": (0,)}, "at least 1 unit"),
    ({"learning_rate": 0.0}, "learning_rate must be > 0"),
    ({"learning_rate": -1e-3}, "learning_rate must be > 0"),
    ({"replay": False, "n_step": 3}, "need a replay buffer"),
    ({"tau": 1.5}, "tau must be in (0, 1]"),
])
def test_impossible_sizes_are_refused_with_one_sentence(fields, phrase):
    with pytest.raises(QlearnError, match=phrase.replace("(", r"\(").replace(")", r"\)").replace("]", r"\]")):
        train(env=CHAIN, algo="dqn", steps=100, dqn=DQNConfig(**fields))


class TwoHeads(nn.Module):
    """A user's own Flax network: a shared tanh layer and a per-action linear read-out."""

    n_actions: int

    @nn.compact
    def __call__(self, obs):
        hidden = nn.tanh(nn.Dense(16)(obs))
        return nn.Dense(self.n_actions)(hidden)


def test_a_flax_module_of_ones_own_replaces_the_mlp(tmp_path):
    from qlearn import runs

    result = train(env=CHAIN, algo="dqn", steps=3000, episodes=3000, seeds=2, gamma=0.9, epsilon=0.5,
                   dqn=small_dqn(), network=TwoHeads(n_actions=1), chunk_steps=BLOCK_STEPS)
    assert isinstance(result.agent.network, TwoHeads)
    np.testing.assert_allclose(q_tables(result)[:, :, 0], [[0.9, 1.0]] * 2, atol=0.05)
    # A run of a registered env saves and loads back with the network given again.
    result = train(env="FrozenLake-v1", algo="dqn", steps=300, episodes=300, seeds=2, dqn=small_dqn(),
                   network=TwoHeads(n_actions=4), chunk_steps=BLOCK_STEPS)
    runs.save_result(result, tmp_path, summary=None)
    with pytest.raises(QlearnError, match="network of the user's own"):
        runs.load(tmp_path)
    with pytest.raises(QlearnError, match="numbers are expected"):  # a different network than the run's
        runs.load(tmp_path, network=TwoHeads(n_actions=2))
    loaded = runs.load(tmp_path, network=TwoHeads(n_actions=4), params="final")
    np.testing.assert_allclose(loaded.qtable, q_tables(result), rtol=1e-6)


def test_the_books_sum_of_squares_steps_twice_as_far_as_half_the_squared_error():
    # no 1/2: each SGD step moves Q by 2 * lr of the TD error, so Q_n = 1 - (1 - 2 * lr)^n
    result = train(env=ONE_STEP, algo="q-network", episodes=5, seeds=2, gamma=0.9, epsilon=0.1,
                   dqn=dataclasses.replace(q_network_config(), loss="sum-squares"), chunk_steps=BLOCK_STEPS)
    np.testing.assert_allclose(q_tables(result)[:, 0, 0], 1 - 0.8**5, rtol=1e-5)  # mse: 1 - 0.9^5


def test_the_books_chapter_6_update_learns_its_scaled_values_and_keeps_the_envs_returns():
    # The chain with the book's update: s1's terminal reward is learned as -1, and s0's target is
    # 0.1 * (0 + 0.9 * -1) = -0.09; the episodes still return the env's 1.
    result = train(env=CHAIN, algo="dqn", steps=3000, episodes=3000, seeds=2, gamma=0.9, epsilon=0.5,
                   dqn=small_dqn(target_scale=0.1, terminal_reward=-1.0), chunk_steps=BLOCK_STEPS)
    np.testing.assert_allclose(q_tables(result)[:, :, 0], [[-0.09, -1.0]] * 2, atol=0.05)
    assert (result.metrics_frame()["return"] == 1.0).all()

