"""The tabular TD rules against updates worked out by hand on a two-state MDP.

Every expected number below is written out as arithmetic in a comment, so a reader can check it
without running anything. The Q-table used throughout (2 states, 2 actions) is

    Q = [[1, 2],     state 0: the state we update, Q(0, 0) = 1
         [3, 5]]     state 1: the next state s', max = 5 at action 1

and the update is Q(0, 0) += alpha * (target - Q(0, 0)) with alpha = 0.5, gamma = 0.9, r = 2.
Most of these numbers are exact in float32; the rest are compared to 1e-6 relative.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qlearn import agents
from qlearn.agents.base import Transition
from qlearn.agents.tabular import (
    double_q_target,
    expected_sarsa_target,
    q_learning_target,
    sarsa_target,
)
from qlearn.envs.core import EnvSpec

ALPHA, GAMMA, REWARD = 0.5, 0.9, 2.0
Q = np.array([[1.0, 2.0], [3.0, 5.0]], np.float32)
SPEC = EnvSpec("two-state", n_actions=2, n_states=2)


def transition(terminated=False, truncated=False, next_action=-1, mask=1.0, obs=0, action=0, next_obs=1):
    return Transition(
        obs=jnp.int32(obs), action=jnp.int32(action), reward=jnp.float32(REWARD),
        next_obs=jnp.int32(next_obs), terminated=jnp.bool_(terminated), truncated=jnp.bool_(truncated),
        next_action=jnp.int32(next_action), mask=jnp.float32(mask),
    )


def state_with(agent, q=Q, q2=None):
    state = agent.init(jax.random.key(0), SPEC)
    state = state.replace(q=jnp.asarray(q))
    if q2 is not None:
        state = state.replace(q2=jnp.asarray(q2, jnp.float32))
    return state


def learned(agent, t, u=0.0, q=Q, q2=None):
    return agent.learn(state_with(agent, q, q2), t, u)


# -- the pure targets ----------------------------------------------------------------------------
def test_targets_by_hand():
    q_next = jnp.array([3.0, 5.0])
    # Q-learning: 2 + 0.9 * max(3, 5) = 2 + 4.5 = 6.5
    assert float(q_learning_target(2.0, 0.9, q_next)) == pytest.approx(6.5)
    # SARSA with a' = 0: 2 + 0.9 * 3 = 4.7
    assert float(sarsa_target(2.0, 0.9, q_next, 0)) == pytest.approx(4.7)
    # Expected SARSA, pi = (0.25, 0.75): 2 + 0.9 * (0.75 + 3.75) = 2 + 0.9 * 4.5 = 6.05
    assert float(expected_sarsa_target(2.0, 0.9, q_next, jnp.array([0.25, 0.75]))) == pytest.approx(6.05)
    # Double Q: A = (7, 1) picks action 0, B = (3, 5) values it: 2 + 0.9 * 3 = 4.7 (not 2 + 0.9 * 5)
    assert float(double_q_target(2.0, 0.9, jnp.array([7.0, 1.0]), q_next)) == pytest.approx(4.7)
    # discount 0 (a terminal s'): the target is the reward alone
    for target in (q_learning_target(2.0, 0.0, q_next), sarsa_target(2.0, 0.0, q_next, 1)):
        assert float(target) == 2.0


# -- Q-learning ----------------------------------------------------------------------------------
def test_q_learning_bootstraps_from_the_max():
    # target = 2 + 0.9 * 5 = 6.5; Q(0,0) = 1 + 0.5 * (6.5 - 1) = 1 + 2.75 = 3.75
    state = learned(agents.q_learning(alpha=ALPHA, gamma=GAMMA), transition())
    expected = Q.copy()
    expected[0, 0] = 3.75
    np.testing.assert_array_equal(np.asarray(state.q), expected)


def test_terminated_does_not_bootstrap():
    # target = 2 (no 0.9 * 5); Q(0,0) = 1 + 0.5 * (2 - 1) = 1.5
    state = learned(agents.q_learning(alpha=ALPHA, gamma=GAMMA), transition(terminated=True))
    assert float(state.q[0, 0]) == 1.5


def test_truncated_bootstraps_as_usual():
    # A time limit is not a terminal state: the same 3.75 as an ordinary step.
    state = learned(agents.q_learning(alpha=ALPHA, gamma=GAMMA), transition(truncated=True))
    assert float(state.q[0, 0]) == 3.75
    # both flags at once (the limit hits on the terminal step): terminated wins, 1.5
    state = learned(agents.q_learning(alpha=ALPHA, gamma=GAMMA), transition(terminated=True, truncated=True))
    assert float(state.q[0, 0]) == 1.5


@pytest.mark.parametrize("rule", ["q-learning", "sarsa", "expected-sarsa", "double-q"])
def test_mask_zero_changes_nothing(rule):
    agent = agents.make_agent(rule, alpha=ALPHA, gamma=GAMMA)
    q2 = Q[::-1] if rule == "double-q" else None
    before = state_with(agent, Q, q2)
    for u in (0.1, 0.9):  # both of Double Q's coins
        after = agent.learn(before, transition(terminated=True, next_action=1, mask=0.0), u)
        np.testing.assert_array_equal(np.asarray(after.q), Q)
        if q2 is not None:
            np.testing.assert_array_equal(np.asarray(after.q2), q2)
        # an idle lane's transitions are not counted either (schedules must not advance)
        assert int(after.step) == 0 and int(after.episode) == 0


def test_counters_count_steps_and_finished_episodes():
    agent = agents.q_learning(alpha=ALPHA, gamma=GAMMA)
    state = state_with(agent)
    for flags in [{}, {"truncated": True}, {}, {"terminated": True}, {"terminated": True, "truncated": True}]:
        state = agent.learn(state, transition(**flags))
    assert int(state.step) == 5
    assert int(state.episode) == 3  # truncated, terminated, both: each ends one episode


def test_alpha_and_gamma_schedules_are_read_at_the_current_step():
    from qlearn import schedules

    # alpha goes 0.5 -> 0.0 over 2 steps; at step 1 it is 0.25.
    agent = agents.q_learning(alpha=schedules.linear(0.5, 0.0, 2), gamma=GAMMA)
    state = state_with(agent).replace(step=jnp.int32(1))
    state = agent.learn(state, transition())
    # Q(0,0) = 1 + 0.25 * (6.5 - 1) = 1 + 1.375 = 2.375
    assert float(state.q[0, 0]) == 2.375


# -- SARSA ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("next_action, expected", [
    (0, 1 + 0.5 * (2 + 0.9 * 3 - 1)),  # 1 + 0.5 * 3.7 = 2.85
    (1, 1 + 0.5 * (2 + 0.9 * 5 - 1)),  # 1 + 0.5 * 5.5 = 3.75
])
def test_sarsa_uses_next_action(next_action, expected):
    state = learned(agents.sarsa(alpha=ALPHA, gamma=GAMMA), transition(next_action=next_action))
    assert float(state.q[0, 0]) == pytest.approx(expected, rel=1e-6)
    assert np.asarray(state.q)[[0, 1, 1], [1, 0, 1]].tolist() == [2.0, 3.0, 5.0]


def test_sarsa_terminated_ignores_next_action():
    # 1 + 0.5 * (2 - 1) = 1.5, whatever a' is
    for next_action in (0, 1):
        state = learned(agents.sarsa(alpha=ALPHA, gamma=GAMMA), transition(terminated=True, next_action=next_action))
        assert float(state.q[0, 0]) == 1.5


def test_sarsa_needs_its_next_action():
    assert agents.sarsa().needs_next_action
    assert not any(agents.make_agent(rule).needs_next_action for rule in ("q-learning", "expected-sarsa", "double-q"))


# -- Expected SARSA ------------------------------------------------------------------------------
# Three actions so that s' can hold a tie: Q(s') = (4, 4, 1), epsilon = 0.3.
Q3 = np.array([[1.0, 0.0, 0.0], [4.0, 4.0, 1.0]], np.float32)
SPEC3 = EnvSpec("two-state-3", n_actions=3, n_states=2)


@pytest.mark.parametrize("tie_break, probs", [
    # random ties: 0.3/3 + 0.7 * (1/2, 1/2, 0) = (0.45, 0.45, 0.10)
    ("random", (0.45, 0.45, 0.10)),
    # first index: 0.3/3 + 0.7 * (1, 0, 0) = (0.80, 0.10, 0.10)
    ("first", (0.80, 0.10, 0.10)),
])
def test_expected_sarsa_expectation_under_epsilon_greedy_with_ties(tie_break, probs):
    agent = agents.expected_sarsa(alpha=ALPHA, gamma=GAMMA, epsilon=0.3, tie_break=tie_break)
    state = agent.init(jax.random.key(0), SPEC3).replace(q=jnp.asarray(Q3))
    np.testing.assert_allclose(np.asarray(agent.action_probs(state, state.q[1])), probs, rtol=1e-6)
    # E[Q(s', A')] = 0.45*4 + 0.45*4 + 0.1*1 = 3.7 (first: 0.8*4 + 0.1*4 + 0.1*1 = 3.7 too: tied
    # values are equal, so only the non-max share matters); target = 2 + 0.9 * 3.7 = 5.33;
    # Q(0,0) = 1 + 0.5 * (5.33 - 1) = 3.165
    state = agent.learn(state, transition())
    assert float(state.q[0, 0]) == pytest.approx(3.165, rel=1e-6)


def test_expected_sarsa_with_epsilon_one_averages_uniformly():
    agent = agents.expected_sarsa(alpha=ALPHA, gamma=GAMMA, epsilon=1.0)
    state = agent.init(jax.random.key(0), SPEC3).replace(q=jnp.asarray(Q3))
    # E = (4 + 4 + 1) / 3 = 3; target = 2 + 2.7 = 4.7; Q(0,0) = 1 + 0.5 * 3.7 = 2.85
    assert float(agent.learn(state, transition()).q[0, 0]) == pytest.approx(2.85, rel=1e-6)


def test_expected_sarsa_with_epsilon_zero_is_q_learning():
    agent = agents.expected_sarsa(alpha=ALPHA, gamma=GAMMA, epsilon=0.0)
    assert float(learned(agent, transition()).q[0, 0]) == 3.75  # the Q-learning number above


def test_expected_sarsa_under_boltzmann():
    # Q(s') = (0, ln 3), T = 1: pi = (1/4, 3/4); E = 0.75 ln 3; target = 2 + 0.9 * 0.75 ln 3
    agent = agents.expected_sarsa(alpha=ALPHA, gamma=GAMMA, exploration="boltzmann", temperature=1.0)
    q = np.array([[1.0, 0.0], [0.0, np.log(3.0)]], np.float32)
    expected = 1 + 0.5 * (2 + 0.9 * 0.75 * np.log(3.0) - 1)
    assert float(learned(agent, transition(), q=q).q[0, 0]) == pytest.approx(expected, rel=1e-6)


def test_expected_sarsa_uses_the_decayed_epsilon():
    from qlearn import schedules

    # epsilon 1.0 * 0.5**2 = 0.25 after 2 episodes: pi(s') = 0.125 + 0.75 * (0, 1) = (0.125, 0.875)
    agent = agents.expected_sarsa(alpha=ALPHA, gamma=GAMMA, epsilon=schedules.exponential(1.0, 0.5))
    state = state_with(agent).replace(episode=jnp.int32(2))
    # E = 0.125 * 3 + 0.875 * 5 = 4.75; target = 2 + 0.9 * 4.75 = 6.275; Q = 1 + 0.5 * 5.275 = 3.6375
    assert float(agent.learn(state, transition()).q[0, 0]) == pytest.approx(3.6375, rel=1e-6)


# -- Double Q ------------------------------------------------------------------------------------
# Table A = Q (s' picks action 1, value 5); table B = [[0, 0], [6, -1]] (s' picks action 0, value 6).
Q_B = np.array([[0.0, 0.0], [6.0, -1.0]], np.float32)


def test_double_q_coin_below_half_updates_table_a_with_b_value():
    state = learned(agents.double_q(alpha=ALPHA, gamma=GAMMA), transition(), u=0.2, q2=Q_B)
    # A picks argmax(3, 5) = 1, B values it at -1: target = 2 + 0.9 * -1 = 1.1
    # A(0,0) = 1 + 0.5 * (1.1 - 1) = 1.05; B unchanged
    assert float(state.q[0, 0]) == pytest.approx(1.05, rel=1e-6)
    np.testing.assert_array_equal(np.asarray(state.q)[1], Q[1])
    np.testing.assert_array_equal(np.asarray(state.q2), Q_B)


def test_double_q_coin_above_half_updates_table_b_with_a_value():
    state = learned(agents.double_q(alpha=ALPHA, gamma=GAMMA), transition(), u=0.7, q2=Q_B)
    # B picks argmax(6, -1) = 0, A values it at 3: target = 2 + 0.9 * 3 = 4.7
    # B(0,0) = 0 + 0.5 * (4.7 - 0) = 2.35; A unchanged
    assert float(state.q2[0, 0]) == pytest.approx(2.35, rel=1e-6)
    np.testing.assert_array_equal(np.asarray(state.q), Q)
    np.testing.assert_array_equal(np.asarray(state.q2)[1], Q_B[1])


def test_double_q_terminated():
    # target = 2 for either table: A(0,0) = 1 + 0.5 * 1 = 1.5; B(0,0) = 0 + 0.5 * 2 = 1
    assert float(learned(agents.double_q(alpha=ALPHA, gamma=GAMMA), transition(terminated=True), 0.2, q2=Q_B).q[0, 0]) == 1.5
    assert float(learned(agents.double_q(alpha=ALPHA, gamma=GAMMA), transition(terminated=True), 0.7, q2=Q_B).q2[0, 0]) == 1.0


def test_double_q_acts_on_the_sum_of_its_tables():
    agent = agents.double_q(tie_break="first")
    state = state_with(agent, Q, Q_B)
    # state 1: A + B = (9, 4) -> action 0, though A alone prefers action 1
    np.testing.assert_array_equal(np.asarray(state.values()), Q + Q_B)
    assert int(agent.act(state, 1, 0.5, explore=False)) == 0
    np.testing.assert_array_equal(np.asarray(agent.policy_probs(state))[1], [1.0, 0.0])


def test_init_fills_tables_with_initial_q():
    for rule in agents.RULES:
        state = agents.make_agent(rule, initial_q=2.5).init(jax.random.key(0), SPEC3)
        assert state.q.shape == (2, 3) and np.all(np.asarray(state.q) == 2.5)
        assert (state.q2 is not None) == (rule == "double-q")


def test_learn_jits_and_vmaps_over_hyperparameters():
    # alpha is an array in the state, so a batch of agents with different alphas is one vmap.
    agent = agents.q_learning(gamma=GAMMA)
    alphas = jnp.array([0.0, 0.5, 1.0])

    def one(alpha):
        state = state_with(agent).replace(alpha=agent.init(jax.random.key(0), SPEC).alpha.replace(start=alpha))
        return agent.learn(state, transition()).q[0, 0]

    # 1 + alpha * 5.5 for alpha = 0, 0.5, 1
    np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(one))(alphas)), [1.0, 3.75, 6.5])
