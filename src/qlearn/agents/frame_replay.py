"""A replay buffer for stacked image observations that keeps each uint8 frame once.

The Atari preprocessing hands the agent a stack of the last `S` (4) 84x84 frames, and consecutive
stacks share `S - 1` of them: storing `obs` and `next_obs` as stacks keeps every frame `2 S` times
(float32 stacks: 28 KiB x 2 per transition, 5.6 GB per 100k transitions; these frames: 7 KiB).
This buffer stores row `t` as the newest frame of `obs_t` with the action, reward and flags, in the
same time-major ring of `T` rows x `E` env streams as `qlearn.agents.replay`, and rebuilds both
stacks when it samples:

- `obs_t` is the frames of rows `t - S + 1 .. t`, except that a stack never reaches back across
  the start of an episode: a row whose predecessor ended (terminated or truncated, as the agent
  was told: a lost life counts, see `qlearn.envs.atari`) starts a stack, and the frames before it
  repeat the first frame, as Gymnasium's `FrameStackObservation` (padding "reset") does;
- `next_obs_t` is `obs_t`'s last `S - 1` frames and the frame of row `t + 1` (the same episode
  goes on there). When row `t` ended its episode, the next frame was never stored: terminated,
  the target does not bootstrap and `next_obs_t` is `obs_t` (unread); truncated and not
  terminated (a time limit, which should bootstrap from the final frame) the row is drawn with
  weight 0, so no target ever bootstraps from a wrong frame (at most one row per episode, and
  ALE's limit is 27,000 agent steps).

Which rows may be drawn: the newest row waits for its next frame; once the ring is full the `S - 1`
oldest rows are not drawn either, since the rows before them (their stacks' frames) are
overwritten. While it fills, the first row ever written is an episode's first obs (the loop stores
from a reset on), so the rows before it count as before an episode's start.

Everything is jit-able and vmappable over a leading lane axis; sizes are static (read off shapes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.agents.replay import NStepBatch


@struct.dataclass
class FrameReplay:
    """`E` env streams of frames, time-major, in a ring of `T` rows.

    Attributes:
        frames: [T, E, H, W] uint8 the newest frame of the observation each action was taken in.
        action: [T, E] int32; reward: [T, E] float32 (as the agent learns from it: clipped).
        terminated: [T, E] bool (a lost life or the game's end); truncated: [T, E] bool.
        position: int32 the next row to write; size: int32 rows written, capped at T.
    """

    frames: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    position: jax.Array
    size: jax.Array

    @property
    def num_rows(self) -> int:
        return self.reward.shape[-2]

    @property
    def num_envs(self) -> int:
        return self.reward.shape[-1]


def frame_replay_init(capacity: int, num_envs: int, frame_shape: tuple) -> FrameReplay:
    """An empty buffer of `capacity // num_envs` rows of `num_envs` frames [H, W] each."""
    rows = capacity // num_envs
    if num_envs < 1 or rows < 2:
        raise ValueError(f"A frame replay needs at least two rows: capacity {capacity} // num_envs {num_envs} = {rows}.")
    grid = (rows, num_envs)
    return FrameReplay(frames=jnp.zeros(grid + tuple(frame_shape), jnp.uint8), action=jnp.zeros(grid, jnp.int32),
                       reward=jnp.zeros(grid, jnp.float32), terminated=jnp.zeros(grid, jnp.bool_),
                       truncated=jnp.zeros(grid, jnp.bool_), position=jnp.int32(0), size=jnp.int32(0))


def frame_replay_add(buffer: FrameReplay, obs, action, reward, terminated, truncated, live=True) -> FrameReplay:
    """Write one row: the newest frame of `obs` [E, H, W, S] and the [E] action, reward and flags
    (`live` False: the row keeps its old contents and nothing moves, as `replay.replay_add`)."""
    row, live = buffer.position, jnp.asarray(live)

    def put(field, value):
        return field.at[row].set(jnp.where(live, jnp.asarray(value, field.dtype), field[row]))

    return buffer.replace(
        frames=put(buffer.frames, obs[..., -1]), action=put(buffer.action, action),
        reward=put(buffer.reward, reward), terminated=put(buffer.terminated, terminated),
        truncated=put(buffer.truncated, truncated),
        position=jnp.where(live, (row + 1) % buffer.num_rows, row),
        size=jnp.where(live, jnp.minimum(buffer.size + 1, buffer.num_rows), buffer.size))


def _oldest_row(buffer: FrameReplay):
    return (buffer.position - buffer.size) % buffer.num_rows


def drawable_ages(buffer: FrameReplay, stack: int):
    """(first, count): the rows that may be drawn, as ages from the oldest row (see the module docstring)."""
    first = jnp.where(buffer.size == buffer.num_rows, stack - 1, 0)
    return first, jnp.maximum(buffer.size - 1 - first, 0)


def stack_offsets(buffer: FrameReplay, rows, envs, ages, stack: int):
    """[B, S] how far back (in rows) each frame of the stack at (rows, envs) lies, oldest first:
    `S - 1 - k` for frame k, held at the episode's first row where the episode is younger."""
    back = jnp.arange(1, stack)                                            # [S - 1]: 1, 2, ...
    earlier = (rows[:, None] - back) % buffer.num_rows                     # [B, S - 1]
    ended = buffer.terminated[earlier, envs[:, None]] | buffer.truncated[earlier, envs[:, None]]
    same_episode = jnp.cumprod(~ended & (ages[:, None] - back >= 0), axis=1)
    reach = jnp.concatenate([jnp.zeros_like(rows)[:, None], jnp.cumsum(same_episode, axis=1)], axis=1)
    return reach[:, ::-1]                                                  # [B, S], newest last


def stacked_frames(buffer: FrameReplay, rows, envs, ages, stack: int) -> jax.Array:
    """[B, H, W, S] uint8 the observation stacks of rows [B] of envs [B]."""
    offsets = stack_offsets(buffer, rows, envs, ages, stack)
    frames = buffer.frames[(rows[:, None] - offsets) % buffer.num_rows, envs[:, None]]  # [B, S, H, W]
    return jnp.moveaxis(frames, 1, -1)


def drawn_pairs(buffer: FrameReplay, uniforms, stack: int):
    """(rows [B], envs [B], ages [B]) int32 drawn uniformly over the drawable (row, env) pairs
    with `uniforms` [B] in [0, 1), oldest first; and whether any is drawable (bool)."""
    first, count = drawable_ages(buffer, stack)
    n_pairs = jnp.maximum(count * buffer.num_envs, 1)
    u = jnp.asarray(uniforms, jnp.float32)
    pair = jnp.minimum(jnp.floor(u * n_pairs.astype(jnp.float32)).astype(jnp.int32), n_pairs - 1)
    ages = first + pair // buffer.num_envs
    rows = (_oldest_row(buffer) + ages) % buffer.num_rows
    return rows, pair % buffer.num_envs, ages, count > 0


def frame_batch(buffer: FrameReplay, rows, envs, ages, gamma, stack: int) -> tuple[NStepBatch, jax.Array]:
    """(the one-step batch of the transitions at (rows, envs), weights [B]: 0 for a time-limit end)."""
    obs = stacked_frames(buffer, rows, envs, ages, stack)
    following = buffer.frames[(rows + 1) % buffer.num_rows, envs]          # [B, H, W]
    terminated, truncated = buffer.terminated[rows, envs], buffer.truncated[rows, envs]
    next_obs = jnp.concatenate([obs[..., 1:], following[..., None]], axis=-1)
    next_obs = jnp.where((terminated | truncated)[:, None, None, None], obs, next_obs)
    weights = jnp.where(truncated & ~terminated, 0.0, 1.0).astype(jnp.float32)
    discount = jnp.where(terminated, 0.0, jnp.asarray(gamma, jnp.float32)).astype(jnp.float32)
    batch = NStepBatch(obs=obs, action=buffer.action[rows, envs], reward=buffer.reward[rows, envs],
                       next_obs=next_obs, discount=discount, terminated=terminated, truncated=truncated)
    return batch, weights


def frame_replay_sample(buffer: FrameReplay, batch_size: int, uniforms, gamma, stack: int):
    """A one-step batch of `batch_size` transitions drawn uniformly with `uniforms` [B] in [0, 1).

    Returns:
        (batch, None, weights [B] float32): an `NStepBatch` (obs, next_obs [B, H, W, S] uint8),
        no priority index, weights 1 (0 for a time-limit end, and all 0 while nothing is drawable).
    """
    del batch_size  # the uniforms' length
    rows, envs, ages, any_drawable = drawn_pairs(buffer, uniforms, stack)
    batch, weights = frame_batch(buffer, rows, envs, ages, gamma, stack)
    return batch, None, jnp.where(any_drawable, weights, 0.0)
