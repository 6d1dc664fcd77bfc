"""Fixed-size replay buffers as arrays inside a compiled loop, with n-step returns and PER.

A buffer holds the streams of `E` parallel environments side by side, time-major: every field is
an array `[T, E, ...]` with `T = capacity // E` rows. `replay_add` writes one row (all `E` envs at
once) at `position` and moves it on, wrapping around, so each env's stream stays contiguous in
time and an n-step window is a gather of `n` consecutive rows (modulo `T`).

Which rows may be sampled. A row is sampled as the start of an n-step window only if all `n` rows
of the window are already written: the `n - 1` newest rows are held back until later rows exist
(even when an episode ended inside their window: simple, and always correct). In chronological
order, counting from the oldest written row `(position - size) % T`, the valid starts are the
offsets `0 .. size - n`; so while the buffer fills they are rows `0 .. size - n`, and once it is
full every row except the `n - 1` just before `position`. A valid window therefore never reads
across the write position, wrap-around included.

Prioritized replay (Schaul et al. 2016, proportional variant). `priority` holds `p_i ** alpha`
already raised; a new row gets `max_priority`, the largest priority seen. Sampling draws i.i.d.
with P(i) = priority_i / sum of valid priorities, by inverse CDF: a cumulative sum over the
flattened `[T * E]` priorities (zeroed where invalid) and a `searchsorted`. That is O(T E) per
batch instead of a sum tree's O(B log(T E)), but it is one fused, branch-free pass that vmaps
over lanes and rebuilds from the priorities each time, so there is no tree to keep in step with
the writes (a sum tree needs a sequential, scatter-heavy update per written or re-prioritised
entry). At 1e5 entries a prioritized batch of 32 took ~1 ms on a busy 2-core CPU (uniform:
~0.2 ms). Precision: the float32 cumulative sum resolves about `total * 2^-24` near its end, so
with 1e5 entries an entry's effective probability is off by about 0.2% of itself (2% at worst),
far below the noise of TD-error priorities.

Everything is jit-able and vmappable over a leading lane axis (vmap the whole buffer); `n_step`,
`batch_size` and `prioritized` are static Python values, the rest may be traced.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ReplayBuffer:
    """`E` env streams, time-major, in a ring of `T` rows.

    Attributes:
        obs: [T, E, *obs_shape] the observation each action was taken in.
        action: [T, E] int32 action taken.
        reward: [T, E] float32 reward received.
        next_obs: [T, E, *obs_shape] the observation the action led to (the final one if the
            episode ended; never a reset observation).
        terminated: [T, E] bool, `next_obs` is terminal (do not bootstrap).
        truncated: [T, E] bool, a time limit cut the episode (bootstrap as usual).
        priority: [T, E] float32 PER priorities `p_i ** alpha`, already raised; 0 where empty.
        max_priority: float32 scalar, the largest priority seen (a new row gets it); starts at 1.
        position: int32, the next row to write.
        size: int32, rows written so far, capped at T.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    priority: jax.Array
    max_priority: jax.Array
    position: jax.Array
    size: jax.Array

    @property
    def num_rows(self) -> int:
        """T, the rows in the ring (static: read from the shapes)."""
        return self.reward.shape[-2]

    @property
    def num_envs(self) -> int:
        """E, the env streams side by side (static)."""
        return self.reward.shape[-1]


@struct.dataclass
class NStepBatch:
    """A batch of n-step transitions, ready for `td.dqn_target`.

    Attributes:
        obs: [B, *obs_shape] the observation at the window's start t.
        action: [B] int32 action taken at t.
        reward: [B] float32 sum_{k<m} gamma^k r_{t+k}, with m the steps actually summed: the window
            stops at the first step whose `terminated` or `truncated` is set, or after n steps.
        next_obs: [B, *obs_shape] `next_obs` of step t+m-1, the observation to bootstrap from.
        discount: [B] float32 gamma^m, or 0 if step t+m-1 terminated (a truncated step still
            bootstraps: a time limit is not a terminal state).
        terminated: [B] bool, truncated: [B] bool, the flags of step t+m-1.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    discount: jax.Array
    terminated: jax.Array
    truncated: jax.Array


# -- building and writing ----------------------------------------------------------------------
def replay_init(capacity: int, num_envs: int, obs_shape: tuple, obs_dtype=jnp.float32) -> ReplayBuffer:
    """An empty buffer of `capacity // num_envs` rows of `num_envs` envs each (the rest is unused)."""
    rows = capacity // num_envs
    if num_envs < 1 or rows < 1:
        raise ValueError(
            f"A replay buffer needs at least one row: capacity {capacity} // num_envs {num_envs} "
            f"= {rows}; give a capacity of at least num_envs."
        )
    grid = (rows, num_envs)
    obs_shape = tuple(obs_shape)
    return ReplayBuffer(
        obs=jnp.zeros(grid + obs_shape, obs_dtype),
        action=jnp.zeros(grid, jnp.int32),
        reward=jnp.zeros(grid, jnp.float32),
        next_obs=jnp.zeros(grid + obs_shape, obs_dtype),
        terminated=jnp.zeros(grid, jnp.bool_),
        truncated=jnp.zeros(grid, jnp.bool_),
        priority=jnp.zeros(grid, jnp.float32),
        max_priority=jnp.float32(1.0),
        position=jnp.int32(0),
        size=jnp.int32(0),
    )


def replay_add(buffer: ReplayBuffer, obs, action, reward, next_obs, terminated, truncated,
               live=True) -> ReplayBuffer:
    """Write one row (each argument has a leading [E]) at `position`; it gets `max_priority`.

    `live` (bool scalar, may be traced) False leaves the buffer as it was: the row is rewritten
    with its old contents. Gating the one row, rather than selecting between two whole buffers,
    keeps an idle lane's step as cheap as a live one's.
    """
    row = buffer.position
    live = jnp.asarray(live)

    def put(field, value):
        return field.at[row].set(jnp.where(live, jnp.asarray(value, field.dtype), field[row]))

    return buffer.replace(
        obs=put(buffer.obs, obs),
        action=put(buffer.action, action),
        reward=put(buffer.reward, reward),
        next_obs=put(buffer.next_obs, next_obs),
        terminated=put(buffer.terminated, terminated),
        truncated=put(buffer.truncated, truncated),
        priority=put(buffer.priority, jnp.full(buffer.priority.shape[1:], buffer.max_priority)),
        position=jnp.where(live, (row + 1) % buffer.num_rows, row),
        size=jnp.where(live, jnp.minimum(buffer.size + 1, buffer.num_rows), buffer.size),
    )


# -- which rows are sampleable -------------------------------------------------------------------
def _oldest_row(buffer: ReplayBuffer):
    """The row written longest ago (0 while filling, `position` once full)."""
    return (buffer.position - buffer.size) % buffer.num_rows


def num_valid_rows(buffer: ReplayBuffer, n_step: int = 1):
    """int32 number of rows whose whole n-step window is written: max(size - n + 1, 0)."""
    return jnp.maximum(buffer.size - n_step + 1, 0)


def valid_rows(buffer: ReplayBuffer, n_step: int = 1):
    """[T] bool, the rows that may start an n-step window (see the module docstring)."""
    age = (jnp.arange(buffer.num_rows) - _oldest_row(buffer)) % buffer.num_rows
    return age < num_valid_rows(buffer, n_step)


def _check_n_step(buffer: ReplayBuffer, n_step: int):
    if not 1 <= n_step <= buffer.num_rows:
        raise ValueError(f"n_step must be in [1, {buffer.num_rows}] (the buffer's rows); got {n_step}.")


# -- sampling ------------------------------------------------------------------------------------
def _uniforms(key, batch_size: int, uniforms):
    """[B] uniforms in [0, 1): the ones given, else drawn from `key`."""
    return jax.random.uniform(key, (batch_size,)) if uniforms is None else jnp.asarray(uniforms, jnp.float32)


def _sample_uniform(buffer: ReplayBuffer, key, batch_size: int, n_step: int, uniforms=None):
    """(row, env) uniform over the valid pairs; weights 1 (0 if none is valid)."""
    n_rows = num_valid_rows(buffer, n_step)
    # One draw over the n_rows * E valid pairs, in chronological order from the oldest row.
    n_pairs = jnp.maximum(n_rows * buffer.num_envs, 1)
    u = _uniforms(key, batch_size, uniforms)
    pair = jnp.minimum(jnp.floor(u * n_pairs.astype(jnp.float32)).astype(jnp.int32), n_pairs - 1)
    rows = (_oldest_row(buffer) + pair // buffer.num_envs) % buffer.num_rows
    envs = pair % buffer.num_envs
    weights = jnp.full((batch_size,), jnp.where(n_rows > 0, 1.0, 0.0), jnp.float32)
    return rows.astype(jnp.int32), envs.astype(jnp.int32), weights


def _sample_prioritized(buffer: ReplayBuffer, key, batch_size: int, n_step: int, beta, uniforms=None):
    """Inverse-CDF draws with P(i) = p_i / sum p over valid entries, and normalised IS weights.

    The weights are w_i = (N P(i))^-beta / max_j w_j with the max over the sampled batch (as
    Dopamine does; OpenAI Baselines divides by the weight of the buffer's smallest priority
    instead), N the number of valid (row, env) entries; the largest weight in a batch is 1.
    """
    num_envs = buffer.num_envs
    valid = valid_rows(buffer, n_step)[:, None]
    flat = jnp.where(valid, buffer.priority, 0.0).reshape(-1)
    cumulative = jnp.cumsum(flat)
    total = cumulative[-1]
    u = _uniforms(key, batch_size, uniforms) * total
    index = jnp.searchsorted(cumulative, u, side="right")
    # u rounded up to `total` would land past the end: the last positive entry is the right one.
    last_positive = flat.shape[0] - 1 - jnp.argmax((flat > 0)[::-1])
    index = jnp.minimum(index, last_positive)
    n_valid = (num_valid_rows(buffer, n_step) * num_envs).astype(jnp.float32)
    probs = flat[index] / jnp.maximum(total, jnp.finfo(jnp.float32).tiny)
    weights = (n_valid * probs) ** -beta
    weights = weights / jnp.max(weights)
    weights = jnp.where(total > 0, weights, 0.0).astype(jnp.float32)
    return (index // num_envs).astype(jnp.int32), (index % num_envs).astype(jnp.int32), weights


def _n_step_batch(buffer: ReplayBuffer, rows, envs, length: int, gamma, n_step) -> NStepBatch:
    """Gather the `length`-step windows starting at (rows [B], envs [B]) and fold their first
    `n_step` steps (an int or an int32 array <= length) into returns."""
    offsets = jnp.arange(length)
    window = (rows[:, None] + offsets) % buffer.num_rows            # [B, length]
    env_col = envs[:, None]
    rewards = buffer.reward[window, env_col]                         # [B, n]
    terminated = buffer.terminated[window, env_col]
    truncated = buffer.truncated[window, env_col]
    ended = (terminated | truncated).astype(jnp.float32)
    # Step k is summed while no earlier step of the window ended the episode.
    alive = jnp.cumprod(jnp.concatenate([jnp.ones_like(ended[:, :1]), 1.0 - ended[:, :-1]], 1), 1)
    if not isinstance(n_step, int) or n_step < length:  # steps past n do not count (a grid's longer window)
        alive = jnp.where(offsets < n_step, alive, 0.0)
    powers = jnp.asarray(gamma, jnp.float32) ** offsets.astype(jnp.float32)  # [n]
    steps = alive.sum(1).astype(jnp.int32)                           # m in [1, n]
    last = steps - 1
    last_row = window[jnp.arange(rows.shape[0]), last]
    last_terminated = buffer.terminated[last_row, envs]
    discount = jnp.asarray(gamma, jnp.float32) ** steps.astype(jnp.float32)
    return NStepBatch(
        obs=buffer.obs[rows, envs],
        action=buffer.action[rows, envs],
        reward=(alive * powers * rewards).sum(1),
        next_obs=buffer.next_obs[last_row, envs],
        discount=jnp.where(last_terminated, 0.0, discount).astype(jnp.float32),
        terminated=last_terminated,
        truncated=buffer.truncated[last_row, envs],
    )


def replay_sample(buffer: ReplayBuffer, key, batch_size: int, n_step=1, gamma=0.99,
                  prioritized: bool = False, alpha=0.6, beta=0.4, uniforms=None, window: int | None = None):
    """Sample `batch_size` n-step transitions from the valid (row, env) entries.

    Args:
        buffer: the buffer (any number of rows written; with fewer than `n_step` rows nothing is
            valid, and the batch is filler with weights 0).
        key: a PRNG key.
        batch_size: static int B.
        n_step: n, an int, or an int32 array (may be traced) when `window` is given.
        gamma: the per-step discount (may be traced).
        prioritized: static; False draws uniformly (weights all 1), True proportionally to
            `priority` with importance weights (see `_sample_prioritized`).
        alpha: unused here: the stored priorities are already raised to alpha by
            `replay_update_priorities`; kept so callers can pass one config to both.
        beta: the importance-sampling exponent (may be traced, e.g. annealed to 1).
        uniforms: [B] uniforms in [0, 1) to draw with instead of `key` (None: drawn from `key`).
            A training loop passes pre-drawn ones: generating random bits inside every gradient
            step made a CartPole DQN step 4x slower on CPU.
        window: static int >= n: the steps each sample gathers, of which the first n count
            (None: n, which must then be an int). A grid over n trains in one program with the
            grid's largest n as the window.

    Returns:
        (batch, (rows [B] int32, envs [B] int32), weights [B] float32): the n-step batch, where it
        came from (for `replay_update_priorities`) and the importance weights.
    """
    del alpha  # see the docstring
    window = n_step if window is None else window
    _check_n_step(buffer, window)
    if prioritized:
        rows, envs, weights = _sample_prioritized(buffer, key, batch_size, n_step, beta, uniforms)
    else:
        rows, envs, weights = _sample_uniform(buffer, key, batch_size, n_step, uniforms)
    return _n_step_batch(buffer, rows, envs, window, gamma, n_step), (rows, envs), weights


def replay_update_priorities(buffer: ReplayBuffer, index, td_error, alpha=0.6, eps=1e-6,
                             ready=True) -> ReplayBuffer:
    """Set priority (|td| + eps)^alpha at index = (rows [B], envs [B]); raise `max_priority`.

    A (row, env) drawn twice in one batch has the same TD error both times (same transition, same
    parameters), so which duplicate the scatter keeps does not matter. `ready` (bool, may be
    traced) False keeps every priority as it was (a gradient step that did not happen).
    """
    rows, envs = index
    priority = (jnp.abs(td_error).astype(jnp.float32) + eps) ** alpha
    priority = jnp.where(ready, priority, buffer.priority[rows, envs])
    highest = jnp.where(ready, jnp.maximum(buffer.max_priority, jnp.max(priority)), buffer.max_priority)
    return buffer.replace(priority=buffer.priority.at[rows, envs].set(priority),
                          max_priority=highest.astype(jnp.float32))
