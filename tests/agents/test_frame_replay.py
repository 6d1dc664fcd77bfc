"""The uint8 frame replay rebuilds the same stacks as a naive buffer of stacked observations.

Random episodes (terminal steps, lost lives, time limits) in a few env streams are written to both
`frame_replay` (one frame a row) and `replay` (the stacks themselves, as given); every drawable
(row, env) of the frame replay must give back the naive buffer's obs, and its next_obs wherever the
episode went on, including after the ring has wrapped around.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qlearn.agents.frame_replay as frame_replay
import qlearn.agents.replay as replay_lib

STACK, FRAME = 4, (3, 2)
add_frame = jax.jit(frame_replay.frame_replay_add)
add_stacks = jax.jit(replay_lib.replay_add)
drawn_pairs = jax.jit(frame_replay.drawn_pairs, static_argnums=2)
frame_batch = jax.jit(frame_replay.frame_batch, static_argnums=5)


def stacked_streams(rng, n_steps: int, n_envs: int, end_probability: float = 0.15):
    """[n_steps, E] random transitions of stacked frames, as `qlearn.envs.atari.FrameStack` stacks
    them: the first frame repeated at an episode's start, and again after a terminal step."""
    obs = np.zeros((n_steps, n_envs, *FRAME, STACK), np.uint8)
    next_obs = np.zeros_like(obs)
    terminated = rng.random((n_steps, n_envs)) < end_probability
    truncated = ~terminated & (rng.random((n_steps, n_envs)) < end_probability / 2)
    for env in range(n_envs):
        stack = np.repeat(rng.integers(0, 256, FRAME, np.uint8)[..., None], STACK, axis=-1)
        for t in range(n_steps):
            obs[t, env] = stack
            frame = rng.integers(0, 256, FRAME, np.uint8)
            next_obs[t, env] = np.concatenate([stack[..., 1:], frame[..., None]], axis=-1)
            if terminated[t, env] or truncated[t, env]:  # a new stack (a reset, or a lost life's restart)
                frame = rng.integers(0, 256, FRAME, np.uint8)
                stack = np.repeat(frame[..., None], STACK, axis=-1)
            else:
                stack = next_obs[t, env]
    action = rng.integers(0, 4, (n_steps, n_envs)).astype(np.int32)
    reward = rng.choice([-1.0, 0.0, 1.0], (n_steps, n_envs)).astype(np.float32)
    return obs, action, reward, next_obs, terminated, truncated


def fill_both(capacity: int, n_steps: int, n_envs: int, seed: int):
    rng = np.random.default_rng(seed)
    obs, action, reward, next_obs, terminated, truncated = stacked_streams(rng, n_steps, n_envs)
    frames = frame_replay.frame_replay_init(capacity, n_envs, FRAME)
    naive = replay_lib.replay_init(capacity, n_envs, (*FRAME, STACK), jnp.uint8)
    for t in range(n_steps):
        frames = add_frame(frames, obs[t], action[t], reward[t], terminated[t], truncated[t])
        naive = add_stacks(naive, obs[t], action[t], reward[t], next_obs[t], terminated[t], truncated[t])
    return frames, naive


def every_drawable_pair(buffer, stack: int):
    """The uniforms that draw each drawable (row, env) pair once, oldest first."""
    _, count = frame_replay.drawable_ages(buffer, stack)
    n_pairs = int(count) * buffer.num_envs
    return (np.arange(n_pairs) + 0.5) / n_pairs


@pytest.mark.parametrize("capacity, n_steps, n_envs, seed", [
    (60, 25, 3, 0),    # filling: the rows before the first one count as before an episode's start
    (60, 20, 1, 1),    # one env stream
    (45, 70, 3, 2),    # wrapped around: 15 rows of 3 envs, written ~5 times over
    (24, 200, 2, 3),   # wrapped many times
])
def test_stacks_equal_a_naive_buffer_of_stacked_observations(capacity, n_steps, n_envs, seed):
    frames, naive = fill_both(capacity, n_steps, n_envs, seed)
    rows, envs, ages, _ = drawn_pairs(frames, every_drawable_pair(frames, STACK), STACK)
    batch, weights = frame_batch(frames, rows, envs, ages, 0.99, STACK)
    rows, envs = np.asarray(rows), np.asarray(envs)
    np.testing.assert_array_equal(batch.obs, np.asarray(naive.obs)[rows, envs])
    np.testing.assert_array_equal(batch.action, np.asarray(naive.action)[rows, envs])
    np.testing.assert_array_equal(batch.reward, np.asarray(naive.reward)[rows, envs])
    terminated, truncated = np.asarray(naive.terminated)[rows, envs], np.asarray(naive.truncated)[rows, envs]
    went_on = ~terminated & ~truncated
    assert went_on.any() and (~went_on).any()
    np.testing.assert_array_equal(np.asarray(batch.next_obs)[went_on], np.asarray(naive.next_obs)[rows, envs][went_on])
    np.testing.assert_array_equal(batch.discount, np.where(terminated, 0.0, np.float32(0.99)))
    # A time limit's end would bootstrap from a final frame the buffer does not keep: weight 0.
    np.testing.assert_array_equal(weights, np.where(truncated & ~terminated, 0.0, 1.0))


@pytest.mark.parametrize("capacity, n_steps, n_envs", [(60, 25, 3), (45, 70, 3)])
def test_every_row_is_drawn_but_the_newest_and_the_overwritten_stacks(capacity, n_steps, n_envs):
    frames, _ = fill_both(capacity, n_steps, n_envs, seed=4)
    n_rows = capacity // n_envs
    rows, envs, _, _ = drawn_pairs(frames, every_drawable_pair(frames, STACK), STACK)
    drawn = set(zip(np.asarray(rows).tolist(), np.asarray(envs).tolist()))
    newest = (n_steps - 1) % n_rows
    if n_steps < n_rows:  # filling: rows 0 .. newest - 1
        expected_rows = set(range(newest))
    else:  # full: all but the newest and the STACK - 1 oldest, whose earlier frames are gone
        oldest = n_steps % n_rows
        expected_rows = set(range(n_rows)) - {newest} - {(oldest + k) % n_rows for k in range(STACK - 1)}
    assert drawn == {(row, env) for row in expected_rows for env in range(n_envs)}


def test_an_empty_buffer_draws_weights_zero():
    frames = frame_replay.frame_replay_init(40, 2, FRAME)
    _, _, weights = frame_replay.frame_replay_sample(frames, 8, np.linspace(0, 0.99, 8), 0.99, STACK)
    np.testing.assert_array_equal(weights, np.zeros(8))


def test_an_idle_row_is_not_written():
    frames = frame_replay.frame_replay_init(40, 2, FRAME)
    obs = np.full((2, *FRAME, STACK), 7, np.uint8)
    flags = np.zeros(2, bool)
    frames = frame_replay.frame_replay_add(frames, obs, np.ones(2, np.int32), np.ones(2), flags, flags, live=False)
    assert int(frames.size) == 0 and int(frames.position) == 0 and not np.asarray(frames.frames).any()
