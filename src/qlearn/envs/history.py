"""Memory for tabular agents: the state is the last K observations and the last action.

A memoryless (observation -> action) policy cannot solve a task that needs to remember a phase
(RepeatCopy: forward, back, forward) or whether it just wrote (DuplicatedInput), and a Q-learner
bootstrapping from an aliased observation may not even find the memoryless solution where one
exists. `observation_history(env, k)` gives it a little memory: the observation becomes the index
of (the last `k` observations, the last action), so a Q-table row is a short history.

The index is `np.ravel_multi_index((o[t-k+1], ..., o[t], a[t-1]), dims)` with
`dims = (n + 1,) * (k - 1) + (n, n_actions + 1)` for `n` observations: older slots have an
extra value `n` for "before the episode", the action slot `n_actions` for "no action yet".
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.envs.core import NativeEnv
from qlearn.envs.wrappers import WRAPPERS, Wrapper
from qlearn.errors import QlearnError

# The largest history table this wrapper builds (states); a Q-table row per state and action.
MAX_STATES = 10_000_000


@struct.dataclass
class HistoryState:
    """The wrapped env's state and the history its observation is made of.

    Attributes:
        inner: the wrapped env's state.
        observations: [k] int32, the last k observations, the newest last (`n` before the episode).
        last_action: int32, the last action (`n_actions` before the first).
    """

    inner: Any
    observations: jax.Array
    last_action: jax.Array


class ObservationHistory(Wrapper):
    """`env` with the last `k` observations and the last action as its observation (see
    `observation_history`).

    Attributes:
        k: observations kept; dims: the index's sizes (`np.ravel_multi_index`).
    """

    def __init__(self, env: NativeEnv, k: int):
        if not isinstance(env, NativeEnv) or not env.spec.is_tabular or not env.spec.n_actions:
            raise QlearnError(f"observation_history got {env!r}; it takes a native env with discrete observations "
                              "and actions, such as qlearn.make('Reverse-v0').")
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not 1 <= k <= 8:
            raise QlearnError(f"k={k!r} is not allowed; give the number of observations to keep, 1 to 8 (e.g. k=2).")
        n, actions = env.spec.n_states, env.spec.n_actions
        self.k = int(k)
        self.dims = (n + 1,) * (self.k - 1) + (n, actions + 1)
        n_states = int(np.prod(self.dims, dtype=object))
        if n_states > MAX_STATES:
            raise QlearnError(f"observation_history({env.spec.id}, k={k}) has {n_states:,} states, more than "
                              f"{MAX_STATES:,}; keep fewer observations.")
        super().__init__(env, dataclasses.replace(env.spec, n_states=n_states))
        self._strides = np.concatenate([np.cumprod(self.dims[::-1])[::-1][1:], [1]]).astype(np.int32)

    def _index(self, observations, last_action) -> jax.Array:
        parts = jnp.concatenate([observations, last_action[None]]).astype(jnp.int32)
        return jnp.sum(parts * self._strides).astype(jnp.int32)

    def _fresh(self, inner) -> HistoryState:
        n, actions = self.env.spec.n_states, self.env.spec.n_actions
        observations = jnp.full(self.k, n, jnp.int32).at[-1].set(self.env.observe(inner))
        return HistoryState(inner=inner, observations=observations, last_action=jnp.int32(actions))

    def reset_env(self, noise: jax.Array, params) -> HistoryState:
        """The wrapped env's start state, no history yet."""
        return self._fresh(self.env.reset_env(noise, params))

    def observe(self, state: HistoryState) -> jax.Array:
        """int32 index of (the last k observations, the last action)."""
        return self._index(state.observations, state.last_action)

    def step_env(self, noise, state, action, params):
        raise NotImplementedError("ObservationHistory steps through step_with_reset (the history restarts with the episode).")

    def step_with_reset(self, noise: jax.Array, state: HistoryState, action, params, reset_state: HistoryState):
        """The wrapped env's step, the history moved on by its observation and `action`."""
        _, inner, reward, terminated, truncated, info = self.env.step_with_reset(
            noise, state.inner, action, params, reset_state.inner)
        moved_on = jnp.concatenate([state.observations[1:], info["final_observation"][None].astype(jnp.int32)])
        continued = HistoryState(inner=inner, observations=moved_on, last_action=jnp.asarray(action, jnp.int32))
        done = terminated | truncated
        restarted = self._fresh(inner)
        new_state = jax.tree.map(lambda r, c: jnp.where(done, r, c), restarted, continued)
        info = {**info, "final_observation": self._index(moved_on, continued.last_action)}
        info.update(self.env.info_for(inner))
        return self.observe(new_state), new_state, reward, terminated, truncated, info

    def info_for(self, state: HistoryState) -> dict:
        return self.env.info_for(state.inner)

    def observation(self, obs):
        raise QlearnError(f"observation_history({self.env.spec.id}) makes its observation from the episode so far, "
                          "not from one Gymnasium observation; act on the native env (qlearn.evaluate) instead.")

    def wrapper_config(self) -> dict:
        return {"kind": "observation_history", "k": self.k}


def observation_history(env: NativeEnv, k: int = 1) -> ObservationHistory:
    """`env` whose observation is the index of its last `k` observations and the last action.

    Args:
        env: a native env with discrete observations and actions (the algorithmic tasks).
        k: how many observations to keep (1: the current one, with the last action).

    `spec.n_states == (n + 1) ** (k - 1) * n * (n_actions + 1)`: Copy (6 observations, 20 actions)
    has 126 states for k=1 and 882 for k=2.
    """
    return ObservationHistory(env, k)


# A run's record names its wrappers; `wrappers.from_config` rebuilds this one by its kind (registered
# here, beside the wrapper, so wrappers.py need not import this module).
WRAPPERS["observation_history"] = observation_history
