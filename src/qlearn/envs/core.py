"""The environment protocol: specs, the auto-resetting `NativeEnv`, and table-driven envs.

Every native environment is a small object with pure, jit-able methods (modelled on gymnax):

    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

`step` auto-resets: when an episode ends it returns the first observation of the next episode and
puts the last observation of the finished one in ``info["final_observation"]``.

Tabular (toy-text) environments are driven by their transition table, exactly as Gymnasium's own
toy-text envs are: a step draws one uniform number ``u`` and takes the first outcome ``k`` whose
cumulative probability exceeds ``u`` (Gymnasium's ``categorical_sample``). The table lives in the
env params, so a batch of different maps or slip probabilities is just a batch of params.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

# An "unlimited" episode length that still fits the int32 step counter.
NO_TIME_LIMIT = np.iinfo(np.int32).max


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """Static facts about an environment: what a learner needs to size its tables and networks.

    Attributes:
        id: the id the env was made with (Gymnasium's current id for native envs).
        n_actions: size of the discrete action space; None for a native env with continuous
            (Box) actions, whose shape and bounds are `action_shape`, `action_low`, `action_high`
            (a host env gives 0 instead, see `HostEnv.action_space`).
        n_states: size of the discrete observation space, or None for Box observations.
        obs_shape: shape of one observation; () for discrete observations.
        max_steps: the time limit in steps, or None when episodes are never truncated.
        reward_threshold: Gymnasium's registered "solved" return, or None.
        kwargs: the keyword arguments the env was made with (for `gymnasium.make(id, **kwargs)`).
        obs_low, obs_high: per-dimension bounds of Box observations (Gymnasium's
            `observation_space.low` / `.high`, `inf` where unbounded), or None.
        action_shape: shape of one continuous action; () for discrete actions.
        action_low, action_high: per-dimension bounds of continuous actions, or None.
    """

    id: str
    n_actions: int | None
    n_states: int | None = None
    obs_shape: tuple[int, ...] = ()
    max_steps: int | None = None
    reward_threshold: float | None = None
    kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    obs_low: tuple[float, ...] | None = None
    obs_high: tuple[float, ...] | None = None
    action_shape: tuple[int, ...] = ()
    action_low: tuple[float, ...] | None = None
    action_high: tuple[float, ...] | None = None

    @property
    def is_tabular(self) -> bool:
        """True when observations are discrete state indices (a Q-table fits)."""
        return self.n_states is not None

@struct.dataclass
class TransitionTable:
    """A finite MDP in Gymnasium's `env.unwrapped.P` form, as dense arrays.

    `P[s][a]` is a list of `(prob, next_state, reward, terminated)` outcomes; here outcome `k` of
    `(s, a)` is `probs[s, a, k]`, `next_state[s, a, k]`, ... Rows with fewer outcomes than `K` are
    padded with zero-probability copies of their last outcome, which can never be drawn.

    Attributes:
        probs: [S, A, K] float32, each `probs[s, a]` sums to 1.
        next_state: [S, A, K] int32.
        reward: [S, A, K] float32.
        terminated: [S, A, K] bool, the episode ends in `next_state` (no bootstrapping).
        success: [S, A, K] bool, the episode ends by reaching the goal (Taxi delivered, FrozenLake
            goal, CliffWalking goal); a subset of `terminated`.
        initial: [S] float32, the reset distribution.
    """

    probs: jax.Array
    next_state: jax.Array
    reward: jax.Array
    terminated: jax.Array
    success: jax.Array
    initial: jax.Array

    @property
    def n_states(self) -> int:
        return self.probs.shape[0]

    @property
    def n_actions(self) -> int:
        return self.probs.shape[1]


@struct.dataclass
class TabularParams:
    """Params of a table-driven env: the MDP itself and the time limit (both vmappable).

    Build them with `tabular_params(table, max_steps)`, which precomputes the cumulative
    distributions a step samples from.

    Attributes:
        table: the transition table.
        max_steps: int32 scalar, truncate after this many steps (`NO_TIME_LIMIT` for none).
        outcome_cdf: [S, A, K] float32, cumulative `table.probs` along K.
        initial_cdf: [S] float32, cumulative `table.initial`.
        outcomes: [S, A, K, 4] float32, `next_state, reward, terminated, success` side by side, so
            a step reads its outcome with one lookup instead of four (state indices are exact in
            float32 below 2**24).
    """

    table: TransitionTable
    max_steps: jax.Array
    outcome_cdf: jax.Array
    initial_cdf: jax.Array
    outcomes: jax.Array


def tabular_params(table: TransitionTable, max_steps: int | jax.Array | None) -> TabularParams:
    """Params for `table` with a time limit of `max_steps` steps (None: no limit)."""
    limit = NO_TIME_LIMIT if max_steps is None else max_steps
    return TabularParams(
        table=table,
        max_steps=jnp.asarray(limit, jnp.int32),
        outcome_cdf=_closed_cdf(table.probs),
        initial_cdf=_closed_cdf(table.initial),
        outcomes=jnp.stack([table.next_state.astype(jnp.float32), table.reward.astype(jnp.float32),
                            table.terminated.astype(jnp.float32), table.success.astype(jnp.float32)], axis=-1),
    )


def _closed_cdf(probs: jax.Array) -> jax.Array:
    """Cumulative `probs` along the last axis, with 2.0 from the last possible outcome on.

    A float32 running sum can end just below 1 (and a float64 uniform near 1 rounds to 1.0 in
    float32); without this a draw above the sum would fall on a trailing zero-probability outcome
    (Taxi's state 499 at reset). Closing the cdf gives it to the last possible outcome instead.
    """
    width = probs.shape[-1]
    last_possible = width - 1 - jnp.argmax(probs[..., ::-1] > 0, axis=-1)
    closed = jnp.arange(width) >= last_possible[..., None]
    return jnp.where(closed, 2.0, jnp.cumsum(probs, axis=-1)).astype(jnp.float32)


@struct.dataclass
class TabularState:
    """State of a table-driven env.

    Attributes:
        state: int32 scalar, the discrete state index (also the observation).
        time: int32 scalar, steps taken in the current episode.
    """

    state: jax.Array
    time: jax.Array


def categorical_sample(cumulative_probs: jax.Array, u: jax.Array) -> jax.Array:
    """Index of the first outcome whose cumulative probability exceeds `u` (Gymnasium's rule).

    A binary search (log2 K gathers, unrolled), so sampling a start state among Taxi's 500
    costs 9 lookups rather than 500 comparisons in every step of a compiled loop.

    Args:
        cumulative_probs: [K] cumulative probabilities, the last one at least 1.
        u: scalar uniform in [0, 1).
    """
    index = jnp.searchsorted(cumulative_probs, u, side="right", method="scan_unrolled")
    return jnp.minimum(index, cumulative_probs.shape[-1] - 1).astype(jnp.int32)


def table_from_gymnasium_P(P: dict, initial: np.ndarray, success=None) -> TransitionTable:
    """Dense `TransitionTable` from Gymnasium's `env.unwrapped.P` dict (tests and foreign envs).

    Args:
        P: `P[s][a] = [(prob, next_state, reward, terminated), ...]`.
        initial: [S] reset distribution.
        success: optional function `(s, a, outcome) -> bool`; default: `terminated`.
    """
    n_states, n_actions = len(P), len(P[0])
    width = max(len(P[s][a]) for s in range(n_states) for a in range(n_actions))
    shape = (n_states, n_actions, width)
    probs = np.zeros(shape, np.float32)
    next_state = np.zeros(shape, np.int32)
    reward = np.zeros(shape, np.float32)
    terminated = np.zeros(shape, bool)
    succeeded = np.zeros(shape, bool)
    for s in range(n_states):
        for a in range(n_actions):
            outcomes = P[s][a]
            for k in range(width):
                prob, s_next, r, term = outcomes[min(k, len(outcomes) - 1)]
                probs[s, a, k] = prob if k < len(outcomes) else 0.0
                next_state[s, a, k] = s_next
                reward[s, a, k] = r
                terminated[s, a, k] = term
                succeeded[s, a, k] = term if success is None else success(s, a, outcomes[min(k, len(outcomes) - 1)])
    return TransitionTable(
        probs=jnp.asarray(probs),
        next_state=jnp.asarray(next_state),
        reward=jnp.asarray(reward),
        terminated=jnp.asarray(terminated),
        success=jnp.asarray(succeeded),
        initial=jnp.asarray(np.asarray(initial, np.float32)),
    )


class NativeEnv:
    """A functional env with auto-reset and a time limit: the protocol the training loop runs.

    Subclasses give `default_params` (a pytree with an int32 `max_steps`), `reset_env`,
    `step_env` and `observe`; this class adds the rest. The number of uniforms one step consumes
    is `noise_size`; `step_with_noise` takes them explicitly, so a training loop can draw a whole
    chunk's random numbers at once and parity tests can replay the exact numbers Gymnasium drew.
    """

    spec: EnvSpec
    noise_size: int = 1
    # rewards that count as a penalty in the metrics (Taxi's illegal pickup/drop-off, the cliff).
    penalty_rewards: tuple[float, ...] = ()

    @property
    def default_params(self):
        """The params the env was made with (a vmappable pytree)."""
        raise NotImplementedError

    # -- the functional API ------------------------------------------------------------------
    def reset(self, key: jax.Array, params=None):
        """Start an episode: `(obs, state)`."""
        params = self.default_params if params is None else params
        noise = jax.random.uniform(key, (self.noise_size,))
        return self.reset_with_noise(noise, params)

    def step(self, key: jax.Array, state, action, params=None):
        """One step with auto-reset: `(obs, state, reward, terminated, truncated, info)`."""
        params = self.default_params if params is None else params
        noise = jax.random.uniform(key, (self.noise_size,))
        return self.step_with_noise(noise, state, action, params)

    def reset_with_noise(self, noise: jax.Array, params):
        """`reset` with its uniforms given: noise [noise_size] in [0, 1)."""
        state = self.reset_env(noise, params)
        return self.observe(state), state

    def step_with_noise(self, noise: jax.Array, state, action, params):
        """`step` with its uniforms given: noise [noise_size] in [0, 1).

        The info dict holds `final_observation` (the observation the action led to, before any
        reset), `penalty` (bool), `success` (bool) and whatever the env adds in `info_for`.
        """
        return self.step_with_reset(noise, state, action, params, self.reset_env(noise, params))

    def step_with_reset(self, noise: jax.Array, state, action, params, reset_state):
        """`step_with_noise` with the next episode's start state given.

        A training loop draws the start states of a whole block of steps at once
        (`reset_env` vmapped over the block's noise) instead of sampling one inside every step.
        """
        next_state, reward, terminated, success = self.step_env(noise, state, action, params)
        time = state.time + 1
        truncated = time >= params.max_steps  # Gymnasium's TimeLimit: may coincide with terminated
        done = terminated | truncated
        next_state = next_state.replace(time=time)
        new_state = jax.tree.map(lambda r, n: jnp.where(done, r, n), reset_state, next_state)
        info = {
            "final_observation": self.observe(next_state),
            "penalty": self.is_penalty(reward),
            "success": success,
        }
        info.update(self.info_for(new_state))
        return self.observe(new_state), new_state, reward, terminated, truncated, info

    # -- the pieces an env gives -------------------------------------------------------------
    def reset_env(self, noise: jax.Array, params):
        """A start state (with `time == 0`) drawn from the uniforms `noise` [noise_size]."""
        raise NotImplementedError

    def step_env(self, noise: jax.Array, state, action, params):
        """The dynamics without reset or time limit: `(state, reward, terminated, success)`."""
        raise NotImplementedError

    def observe(self, state):
        """The observation of `state`."""
        raise NotImplementedError

    def is_penalty(self, reward: jax.Array) -> jax.Array:
        """Whether `reward` is one of this env's penalty rewards."""
        penalty = jnp.bool_(False)
        for value in self.penalty_rewards:
            penalty = penalty | (reward == value)
        return penalty

    def info_for(self, state) -> dict:
        """Extra info for the observation in `state` (Taxi's `action_mask`)."""
        return {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.spec.id!r})"


class TabularEnv(NativeEnv):
    """A functional env stepped by its transition table, with auto-reset and a time limit.

    Subclasses build the table (`build_table`) and may add state (Taxi's fickle passenger) by
    overriding `reset_env` / `step_env`.
    """

    # uniforms per step: [0] the transition outcome, [1] the reset state on auto-reset.
    noise_size: int = 2
    # False when the dynamics hold more than the table (Taxi's fickle passenger): value iteration
    # on `transition_table` is then only an approximation of the env.
    table_is_exact: bool = True

    def __init__(self, spec: EnvSpec, table: TransitionTable):
        self.spec = spec
        self._table = table

    @property
    def default_params(self) -> TabularParams:
        """The params the env was made with: its table and `spec.max_steps`.

        Made once and kept (while the table and time limit are the same objects and value):
        building them runs a dozen small array programs, a third of a second on Taxi, and a
        training job reads them several times.
        """
        made = self.__dict__.get("_made_params")
        if made is None or made[0] is not self._table or made[1] != self.spec.max_steps:
            made = (self._table, self.spec.max_steps, tabular_params(self._table, self.spec.max_steps))
            self._made_params = made
        return made[2]

    def transition_table(self, params: TabularParams | None = None) -> TransitionTable:
        """The MDP as arrays (`P[s, a, k]`, ...), equal to Gymnasium's `env.unwrapped.P`."""
        return (self.default_params if params is None else params).table

    def observe(self, state: TabularState) -> jax.Array:
        """The int32 state index."""
        return state.state

    def reset_env(self, noise: jax.Array, params: TabularParams) -> TabularState:
        """Draw a start state from `table.initial` with `noise[-1]` (the reset uniform)."""
        start = categorical_sample(params.initial_cdf, noise[-1])
        return TabularState(state=start, time=jnp.int32(0))

    def step_env(self, noise: jax.Array, state: TabularState, action, params: TabularParams):
        """Sample one outcome of `(state, action)` with `noise[0]`: `(state, r, term, success)`."""
        s = state.state
        if params.outcome_cdf.shape[-1] == 1:  # deterministic dynamics: nothing to draw
            k = 0
        else:
            k = categorical_sample(params.outcome_cdf[s, action], noise[0])
        next_state, reward, terminated, success = params.outcomes[s, action, k]
        return (state.replace(state=next_state.astype(jnp.int32)), reward, terminated > 0, success > 0)


def time_limit(max_steps: int | None) -> jax.Array:
    """`max_steps` as the int32 params field (None: `NO_TIME_LIMIT`)."""
    return jnp.asarray(NO_TIME_LIMIT if max_steps is None else max_steps, jnp.int32)


def uniform_between(noise: jax.Array, low, high) -> jax.Array:
    """`low + (high - low) * noise`: numpy's `Generator.uniform(low, high)` on the same uniforms."""
    return low + (high - low) * noise
