"""Tabular agents: Q-learning, SARSA, Expected SARSA and Double Q-learning on one Q-table.

The TD targets are unbatched pure functions in the style of rlax, each tested against numbers
worked out by hand. `discount` is `gamma * (1 - terminated)`: a terminal next state contributes
nothing, a truncated one is bootstrapped as usual.
"""

from __future__ import annotations

import dataclasses
import numbers

import jax
import jax.numpy as jnp
from flax import struct

import qlearn.exploration as exploration
from qlearn.agents.algos import TABULAR_RULES
from qlearn.agents.base import Transition
from qlearn.limits import check_finite
from qlearn.schedules import Schedule, as_schedule

RULES = TABULAR_RULES


# -- TD targets (unbatched) --------------------------------------------------------------------
def q_learning_target(reward, discount, q_next):
    """r + discount * max_a' Q(s', a')."""
    return reward + discount * q_next.max()


def sarsa_target(reward, discount, q_next, next_action):
    """r + discount * Q(s', a') for the action a' the policy will take."""
    return reward + discount * q_next[next_action]


def expected_sarsa_target(reward, discount, q_next, next_probs):
    """r + discount * sum_a' pi(a'|s') Q(s', a')."""
    return reward + discount * jnp.dot(next_probs, q_next)


def double_q_target(reward, discount, q_next_select, q_next_evaluate):
    """r + discount * Q_B(s', argmax_a' Q_A(s', a')): one table picks, the other values."""
    return reward + discount * q_next_evaluate[jnp.argmax(q_next_select)]


# -- state ---------------------------------------------------------------------------------------
@struct.dataclass
class TabularState:
    """A tabular agent's learned values and hyperparameters.

    Attributes:
        q: [S, A] Q-table (Double Q: table A), float32 or float64 (the agent's `q_dtype`).
        q2: [S, A] table B for Double Q (same dtype), else None.
        alpha, gamma, epsilon, temperature: schedules of the learning rate, discount, exploration
            rate and Boltzmann temperature.
        step: int32 transitions learned from; episode: int32 episodes finished.
    """

    q: jax.Array
    q2: jax.Array | None
    alpha: Schedule
    gamma: Schedule
    epsilon: Schedule
    temperature: Schedule
    step: jax.Array
    episode: jax.Array

    def values(self) -> jax.Array:
        """[S, A] the Q-values the agent acts on (Double Q: the sum of both tables)."""
        return self.q if self.q2 is None else self.q + self.q2


@dataclasses.dataclass(frozen=True)
class TabularAgent:
    """A Q-table agent. Static fields choose the rule; numbers go into its state.

    Attributes:
        rule: "q-learning", "sarsa", "expected-sarsa" or "double-q".
        alpha, gamma, epsilon, temperature: numbers or `qlearn.schedules.Schedule`s.
        exploration: "epsilon-greedy", "boltzmann" or "greedy".
        initial_q: the value every Q-table entry starts at (0 as in the book; > 0 is optimistic).
        tie_break: "random" (default) or "first" (NumPy's argmax, as in the book).
        q_dtype: "float32" (default) or "float64", the Q-table's and its TD update's precision
            (float64 traces only under `qlearn.precision.q_precision`, JAX's x64 mode).
    """

    rule: str = "q-learning"
    alpha: float | Schedule = 0.1
    gamma: float | Schedule = 0.99
    epsilon: float | Schedule = 0.1
    temperature: float | Schedule = 1.0
    exploration: str = "epsilon-greedy"
    initial_q: float = 0.0
    tie_break: str = "random"
    q_dtype: str = "float32"

    def __post_init__(self):
        # A temperature given as a number is checked here; schedules and grids are the config's.
        if isinstance(self.temperature, numbers.Real):
            check_finite(self.temperature, "the Boltzmann temperature", least=0.0, strict=True)

    @property
    def name(self) -> str:
        return self.rule

    @property
    def needs_next_action(self) -> bool:
        """SARSA bootstraps from the action it will actually take next."""
        return self.rule == "sarsa"

    @property
    def noise_size(self) -> int:
        """Uniforms the training loop draws per step: one per decision, one for Double Q's coin."""
        return 2 if self.rule in ("sarsa", "double-q") else 1

    def init(self, key: jax.Array, spec) -> TabularState:
        """A fresh state: Q-tables filled with `initial_q`, counters at zero."""
        del key  # Q-tables start at a constant, not at random
        shape = (spec.n_states, spec.n_actions)
        q = jnp.full(shape, self.initial_q, jnp.dtype(self.q_dtype))
        return TabularState(
            q=q,
            q2=q if self.rule == "double-q" else None,
            alpha=as_schedule(self.alpha),
            gamma=as_schedule(self.gamma),
            epsilon=as_schedule(self.epsilon),
            temperature=as_schedule(self.temperature),
            step=jnp.int32(0),
            episode=jnp.int32(0),
        )

    # -- acting --------------------------------------------------------------------------------
    def act(self, state: TabularState, obs, u, explore: bool = True):
        """The action in state index `obs`; `explore=False` gives the greedy policy."""
        q_row = state.values()[obs]
        if not explore or self.exploration == "greedy":
            return exploration.greedy(q_row, u, self.tie_break)
        if self.exploration == "boltzmann":
            return exploration.boltzmann(q_row, u, state.temperature(state.step, state.episode))
        return exploration.epsilon_greedy(q_row, u, self._epsilon(state), self.tie_break)

    def action_probs(self, state: TabularState, q_row, explore: bool = True):
        """[A] probabilities `act` gives each action, for the Q-values `q_row`."""
        if not explore or self.exploration == "greedy":
            return exploration.greedy_probs(q_row, self.tie_break)
        if self.exploration == "boltzmann":
            return exploration.boltzmann_probs(q_row, state.temperature(state.step, state.episode))
        return exploration.epsilon_greedy_probs(q_row, self._epsilon(state), self.tie_break)

    def policy_probs(self, state: TabularState, n_states: int | None = None, explore: bool = False):
        """[S, A] the policy as probabilities (the greedy one by default), for exact evaluation."""
        del n_states  # the Q-table knows it
        return jax.vmap(lambda row: self.action_probs(state, row, explore))(state.values())

    def _epsilon(self, state: TabularState):
        return state.epsilon(state.step, state.episode)

    # -- learning ------------------------------------------------------------------------------
    def learn(self, state: TabularState, t: Transition, u=0.0) -> TabularState:
        """One TD update of Q(obs, action) toward the rule's target, weighted by `t.mask`, in the
        Q-table's dtype (the float32 schedules and rewards cast up to a float64 table's)."""
        dtype = state.q.dtype
        alpha = state.alpha(state.step, state.episode).astype(dtype)
        discount = state.gamma(state.step, state.episode).astype(dtype) * (1.0 - t.terminated.astype(dtype))
        t = t.replace(reward=t.reward.astype(dtype), mask=t.mask.astype(dtype))
        if self.rule == "double-q":
            state = self._learn_double(state, t, u, alpha, discount)
        else:
            q_next = state.q[t.next_obs]
            if self.rule == "q-learning":
                target = q_learning_target(t.reward, discount, q_next)
            elif self.rule == "sarsa":
                target = sarsa_target(t.reward, discount, q_next, t.next_action)
            else:
                next_probs = self.action_probs(state, q_next)
                target = expected_sarsa_target(t.reward, discount, q_next, next_probs)
            td_error = target - state.q[t.obs, t.action]
            state = state.replace(q=state.q.at[t.obs, t.action].add(t.mask * alpha * td_error))
        return self._count(state, t)

    def _learn_double(self, state, t, u, alpha, discount):
        """Update table A (coin u < 0.5) with B's value of A's choice, or B with A's of B's."""
        update_a = u < 0.5
        # Select rows, not tables: a where() over whole tables would copy both every step.
        next_a, next_b = state.q[t.next_obs], state.q2[t.next_obs]
        picker, valuer = jnp.where(update_a, next_a, next_b), jnp.where(update_a, next_b, next_a)
        target = double_q_target(t.reward, discount, picker, valuer)
        current = jnp.where(update_a, state.q[t.obs, t.action], state.q2[t.obs, t.action])
        delta = t.mask * alpha * (target - current)
        q = state.q.at[t.obs, t.action].add(jnp.where(update_a, delta, 0.0))
        q2 = state.q2.at[t.obs, t.action].add(jnp.where(update_a, 0.0, delta))
        return state.replace(q=q, q2=q2)

    @staticmethod
    def _count(state, t: Transition):
        done = (t.terminated | t.truncated).astype(jnp.int32)
        live = (t.mask > 0).astype(jnp.int32)
        return state.replace(step=state.step + live, episode=state.episode + live * done)
