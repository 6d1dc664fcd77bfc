"""Replay buffers against hand-written streams: ring layout, n-step windows, uniform and PER sampling.

Two streams are used throughout.

STREAM (8 rows x 2 envs, 7 rows written, gamma = 0.5, n = 3), env 0 terminates at step 2 and is
truncated at step 4; env 1 never ends:

    step i          0    1    2    3    4    5    6
    env 0 reward    1    2    4    8   16   32   64     terminated at 2, truncated at 4
    env 1 reward    3    5    7    9   11   13   15
    obs             env 0: i,       env 1: 50 + i
    next_obs        env 0: 10 + i,  env 1: 20 + i

With size 7 and n = 3 the valid starts are rows 0..4 (rows 5 and 6 lack their last steps).

RING (capacity 4, one env, 6 rows added): step i has reward 2^i, obs 100 + i, next_obs 10 + i, so
rows hold steps [4, 5, 2, 3], position = 2, and the oldest step (2) sits at row 2.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qlearn.agents.replay import (
    ReplayBuffer,
    num_valid_rows,
    replay_add,
    replay_init,
    replay_sample,
    replay_update_priorities,
    valid_rows,
)

# Compiling is the slow part of these tests: one batch size, and gamma and beta always passed as
# traced arguments, keep the distinct programs to one per (buffer shape, n_step, prioritized).
BATCH = 4096
_sample = jax.jit(replay_sample, static_argnames=("batch_size", "n_step", "prioritized"))
add = jax.jit(replay_add)
valid = jax.jit(valid_rows, static_argnames="n_step")


def sample(buffer, key, batch_size=BATCH, n_step=1, gamma=0.5, prioritized=False, beta=0.4):
    return _sample(buffer, key, batch_size=batch_size, n_step=n_step, gamma=gamma, prioritized=prioritized,
                   alpha=0.6, beta=beta)

ENV0_REWARD = [1, 2, 4, 8, 16, 32, 64]
ENV1_REWARD = [3, 5, 7, 9, 11, 13, 15]
NO_FLAGS = (jnp.zeros(2, bool), jnp.zeros(2, bool))   # terminated, truncated of two envs


@functools.cache
def stream_buffer(steps=7) -> ReplayBuffer:
    buffer = replay_init(16, 2, ())
    for i in range(steps):
        buffer = add(
            buffer,
            obs=jnp.array([i, 50 + i], jnp.float32),
            action=jnp.array([i % 2, (i + 1) % 2]),
            reward=jnp.array([ENV0_REWARD[i], ENV1_REWARD[i]], jnp.float32),
            next_obs=jnp.array([10 + i, 20 + i], jnp.float32),
            terminated=jnp.array([i == 2, False]),
            truncated=jnp.array([i == 4, False]),
        )
    return buffer


@functools.cache
def ring_buffer(steps=6, capacity=4) -> ReplayBuffer:
    buffer = replay_init(capacity, 1, ())
    for i in range(steps):
        buffer = add(buffer, jnp.array([100.0 + i]), jnp.array([i]), jnp.array([2.0**i]),
                     jnp.array([10.0 + i]), jnp.array([False]), jnp.array([False]))
    return buffer


def sampled_entries(batch, index):
    """{(row, env): (obs, reward, discount, next_obs, terminated, truncated)} of every draw."""
    rows, envs = np.asarray(index[0]), np.asarray(index[1])
    fields = [np.asarray(x) for x in (batch.obs, batch.reward, batch.discount, batch.next_obs,
                                      batch.terminated, batch.truncated)]
    out = {}
    for b, key in enumerate(zip(rows.tolist(), envs.tolist())):
        value = tuple(f[b].item() for f in fields)
        assert out.setdefault(key, value) == value, f"{key} gave two different windows"
    return out


# -- ring layout ---------------------------------------------------------------------------------
def test_init_shapes_and_dtypes():
    buffer = replay_init(10, 3, (4, 2), jnp.uint8)   # 10 // 3 = 3 rows
    assert buffer.obs.shape == buffer.next_obs.shape == (3, 3, 4, 2)
    assert buffer.obs.dtype == jnp.uint8
    assert buffer.action.dtype == jnp.int32 and buffer.reward.dtype == jnp.float32
    assert buffer.terminated.dtype == jnp.bool_ and buffer.priority.shape == (3, 3)
    assert int(buffer.size) == int(buffer.position) == 0 and float(buffer.max_priority) == 1.0
    with pytest.raises(ValueError, match="at least one row"):
        replay_init(2, 3, ())


def test_wrap_around_overwrites_the_oldest_rows():
    partly = ring_buffer(steps=3)
    assert (int(partly.position), int(partly.size)) == (3, 3)
    buffer = ring_buffer(steps=6)
    # steps 4 and 5 overwrote steps 0 and 1 in rows 0 and 1; rows 2 and 3 still hold steps 2, 3
    np.testing.assert_array_equal(buffer.obs[:, 0], [104, 105, 102, 103])
    np.testing.assert_array_equal(buffer.reward[:, 0], [16, 32, 4, 8])
    np.testing.assert_array_equal(buffer.next_obs[:, 0], [14, 15, 12, 13])
    np.testing.assert_array_equal(buffer.action[:, 0], [4, 5, 2, 3])
    assert int(buffer.position) == 2      # 6 % 4
    assert int(buffer.size) == 4          # capped at T


def test_wrap_around_with_several_envs():
    buffer = replay_init(8, 2, (2,))      # 4 rows x 2 envs
    for i in range(5):
        obs = jnp.array([[i, 0], [i, 1]], jnp.float32)
        buffer = add(buffer, obs, jnp.array([i, -i]), jnp.zeros(2), obs + 1, *NO_FLAGS)
    # step 4 went to row 0 for both envs; rows 1..3 keep steps 1..3
    np.testing.assert_array_equal(buffer.obs[:, :, 0], [[4, 4], [1, 1], [2, 2], [3, 3]])
    np.testing.assert_array_equal(buffer.obs[:, :, 1], [[0, 1]] * 4)
    np.testing.assert_array_equal(buffer.action, [[4, -4], [1, -1], [2, -2], [3, -3]])
    assert (int(buffer.position), int(buffer.size)) == (1, 4)


def test_valid_rows_exclude_the_newest_n_minus_one():
    filling = stream_buffer(7)            # 8 rows, 7 written
    np.testing.assert_array_equal(valid(filling, n_step=3), [1, 1, 1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(valid(filling, n_step=1), [1, 1, 1, 1, 1, 1, 1, 0])
    full = ring_buffer(6)                 # full, position 2: the rows just before it are 1, then 0
    np.testing.assert_array_equal(valid(full, n_step=2), [1, 0, 1, 1])
    np.testing.assert_array_equal(valid(full, n_step=3), [0, 0, 1, 1])
    assert int(num_valid_rows(ring_buffer(1), 2)) == 0


# -- n-step windows --------------------------------------------------------------------------------
# (row, env) -> (obs, reward, discount, next_obs, terminated, truncated) for STREAM, n = 3, gamma = 0.5
STREAM_N3 = {
    # env 0: start 0 sums steps 0..2 and stops at the terminal step 2: 1 + 0.5*2 + 0.25*4 = 3
    (0, 0): (0.0, 3.0, 0.0, 12.0, True, False),
    (1, 0): (1.0, 4.0, 0.0, 12.0, True, False),      # 2 + 0.5*4, terminal: discount 0
    (2, 0): (2.0, 4.0, 0.0, 12.0, True, False),      # the terminal step alone
    (3, 0): (3.0, 16.0, 0.25, 14.0, False, True),    # 8 + 0.5*16, truncated at m = 2: 0.5^2
    (4, 0): (4.0, 16.0, 0.5, 14.0, False, True),     # truncated step alone: m = 1, 0.5^1
    # env 1: full windows, discount 0.5^3 = 0.125, next_obs of step t+2
    (0, 1): (50.0, 7.25, 0.125, 22.0, False, False),  # 3 + 0.5*5 + 0.25*7
    (1, 1): (51.0, 10.75, 0.125, 23.0, False, False),  # 5 + 3.5 + 2.25
    (2, 1): (52.0, 14.25, 0.125, 24.0, False, False),  # 7 + 4.5 + 2.75
    (3, 1): (53.0, 17.75, 0.125, 25.0, False, False),  # 9 + 5.5 + 3.25
    (4, 1): (54.0, 21.25, 0.125, 26.0, False, False),  # 11 + 6.5 + 3.75
}


@pytest.mark.parametrize("prioritized", [False, True])
def test_n_step_returns_on_the_hand_written_stream(prioritized):
    batch, index, _ = sample(stream_buffer(), jax.random.key(0), batch_size=BATCH, n_step=3, gamma=0.5,
                             prioritized=prioritized)
    # every valid (row, env) is drawn, every draw is one of them, and each equals its hand value
    assert sampled_entries(batch, index) == STREAM_N3
    np.testing.assert_array_equal(batch.action, (np.asarray(index[0]) + np.asarray(index[1])) % 2)


def test_one_step_batch_is_the_stored_transition():
    batch, index, weights = sample(stream_buffer(), jax.random.key(1), batch_size=BATCH, n_step=1, gamma=0.5)
    got = sampled_entries(batch, index)
    assert set(got) == {(r, e) for r in range(7) for e in range(2)}     # all 7 written rows valid
    for (row, env), (obs, reward, discount, next_obs, terminated, truncated) in got.items():
        assert reward == [ENV0_REWARD, ENV1_REWARD][env][row]
        assert next_obs == [10, 20][env] + row
        assert terminated == (env == 0 and row == 2) and truncated == (env == 0 and row == 4)
        assert discount == (0.0 if terminated else 0.5)
    np.testing.assert_array_equal(weights, np.ones(BATCH))


def test_windows_never_cross_the_write_position():
    # RING rows hold steps [4, 5, 2, 3], position 2; gamma = 0.5
    ring = ring_buffer()
    batch, index, _ = sample(ring, jax.random.key(2), batch_size=BATCH, n_step=2, gamma=0.5)
    assert sampled_entries(batch, index) == {
        (2, 0): (102.0, 8.0, 0.25, 13.0, False, False),    # steps 2, 3: 4 + 0.5*8
        (3, 0): (103.0, 16.0, 0.25, 14.0, False, False),   # steps 3, 4 (row 3 -> row 0): 8 + 0.5*16
        (0, 0): (104.0, 32.0, 0.25, 15.0, False, False),   # steps 4, 5: 16 + 0.5*32
        # row 1 (step 5) is never drawn: its window would read row 2, i.e. step 2 (32 + 0.5*4)
    }
    batch, index, _ = sample(ring, jax.random.key(3), batch_size=BATCH, n_step=3, gamma=0.5)
    assert sampled_entries(batch, index) == {
        (2, 0): (102.0, 12.0, 0.125, 14.0, False, False),  # 4 + 0.5*8 + 0.25*16
        (3, 0): (103.0, 24.0, 0.125, 15.0, False, False),  # 8 + 0.5*16 + 0.25*32
    }


def reference_windows(rewards, terminated, truncated, next_obs, steps, n, gamma):
    """{(row, env): (reward, discount, next_obs)} by walking each env's stream step by step.

    `rewards` etc. are [steps, E] in the order written; step i sits in row i % T. Only the last
    T steps are still stored, and of those the n - 1 newest cannot start a window.
    """
    rows_total = 6
    out = {}
    for start in range(max(0, steps - rows_total), steps - n + 1):
        for env in range(rewards.shape[1]):
            total, k = 0.0, 0
            while True:
                total += gamma**k * rewards[start + k, env]
                k += 1
                if terminated[start + k - 1, env] or truncated[start + k - 1, env] or k == n:
                    break
            last = start + k - 1
            discount = 0.0 if terminated[last, env] else gamma**k
            out[(start % rows_total, env)] = (total, discount, next_obs[last, env])
    return out


@pytest.mark.parametrize("prioritized", [False, True])
@pytest.mark.parametrize("steps", [5, 6, 10, 13])
def test_n_step_windows_match_a_step_by_step_reference(steps, prioritized):
    # 6 rows x 3 envs, random rewards and ~30% end flags, wrapped 0, 0, 1 and 2 times past full
    rng = np.random.default_rng(steps)
    rewards = rng.integers(-4, 5, (steps, 3)).astype(np.float32)
    terminated = rng.random((steps, 3)) < 0.15
    truncated = (rng.random((steps, 3)) < 0.15) & ~terminated
    next_obs = rng.integers(0, 1000, (steps, 3)).astype(np.float32)
    buffer = replay_init(18, 3, ())
    for i in range(steps):
        buffer = add(buffer, jnp.full(3, i, jnp.float32), jnp.zeros(3), rewards[i], next_obs[i],
                     terminated[i], truncated[i])
    batch, index, _ = sample(buffer, jax.random.key(steps), n_step=3, gamma=0.5, prioritized=prioritized)
    got = {key: (r, d, o) for key, (_, r, d, o, _, _) in sampled_entries(batch, index).items()}
    want = reference_windows(rewards, terminated, truncated, next_obs, steps, 3, 0.5)
    assert set(got) == set(want)
    for key in want:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-6, err_msg=str(key))


@pytest.mark.parametrize("prioritized", [False, True])
def test_a_buffer_too_short_for_the_window_gives_zero_weights(prioritized):
    _, _, weights = sample(ring_buffer(steps=2), jax.random.key(0), batch_size=BATCH, n_step=3,
                           prioritized=prioritized)
    np.testing.assert_array_equal(weights, np.zeros(BATCH))
    with pytest.raises(ValueError, match="n_step"):
        replay_sample(ring_buffer(), jax.random.key(0), 4, n_step=5)


# -- uniform sampling --------------------------------------------------------------------------------
def chi_square(counts, probs):
    counts = np.asarray(counts, float)
    expected = counts.sum() * np.asarray(probs)
    return float(((counts - expected) ** 2 / expected).sum())


# 0.999 quantiles of chi-square with 9, 2 and 5 degrees of freedom (scipy.stats.chi2.ppf(0.999, k))
CHI2_999 = {9: 27.877, 2: 13.816, 5: 20.515}


def test_uniform_sampling_covers_valid_entries_uniformly():
    counts = np.zeros((8, 2))
    for seed in range(10):
        _, index, _ = sample(stream_buffer(), jax.random.key(100 + seed), batch_size=BATCH, n_step=3)
        np.add.at(counts, tuple(np.asarray(i) for i in index), 1)
    draws = 10 * BATCH
    assert counts[5:].sum() == 0                                # rows 5..7 are never valid
    valid_counts = counts[:5].ravel()                           # 10 entries, 4096 expected each
    assert np.abs(valid_counts - draws / 10).max() < 5 * np.sqrt(draws * 0.1 * 0.9)   # 5 sigma = 304
    assert chi_square(valid_counts, np.full(10, 0.1)) < CHI2_999[9]


def test_uniform_sampling_after_wrap_around():
    _, (rows, _), _ = sample(ring_buffer(), jax.random.key(5), batch_size=BATCH, n_step=2)
    counts = np.bincount(np.asarray(rows), minlength=4)
    assert counts[1] == 0
    assert chi_square(counts[[0, 2, 3]], np.full(3, 1 / 3)) < CHI2_999[2]


# -- prioritized sampling -----------------------------------------------------------------------------
# 4 rows x 2 envs, full, position 0, n = 2: row 3 (just before position) is invalid.
PRIORITY = np.array([[1.0, 2.0], [3.0, 4.0], [0.5, 1.5], [100.0, 100.0]], np.float32)


@functools.cache
def prioritized_buffer():
    buffer = replay_init(8, 2, ())
    for i in range(4):
        buffer = add(buffer, jnp.full(2, i, jnp.float32), jnp.zeros(2), jnp.ones(2), jnp.full(2, i + 1.0),
                     jnp.zeros(2, bool), jnp.zeros(2, bool))
    assert (int(buffer.position), int(buffer.size)) == (0, 4)
    return buffer.replace(priority=jnp.asarray(PRIORITY))


def test_prioritized_frequencies_match_priorities():
    counts = np.zeros((4, 2))
    for seed in range(50):                          # 50 batches of 4096: 204,800 draws
        _, index, _ = sample(prioritized_buffer(), jax.random.key(200 + seed), batch_size=BATCH, n_step=2,
                             prioritized=True)
        np.add.at(counts, tuple(np.asarray(i) for i in index), 1)
    draws = 50 * BATCH
    assert counts[3].sum() == 0                     # priority 100, but its window is incomplete
    # valid priorities sum to 1 + 2 + 3 + 4 + 0.5 + 1.5 = 12
    probs = PRIORITY[:3].ravel() / 12.0
    freq = counts[:3].ravel() / draws
    standard_error = np.sqrt(probs * (1 - probs) / draws)
    assert np.all(np.abs(freq - probs) < 4 * standard_error), (freq, probs)
    assert chi_square(counts[:3].ravel(), probs) < CHI2_999[5]


def test_prioritized_weights_are_normalised_by_the_batch_max():
    beta = 0.4
    _, (rows, envs), weights = sample(prioritized_buffer(), jax.random.key(7), batch_size=BATCH, n_step=2,
                                      prioritized=True, beta=beta)
    p = PRIORITY[np.asarray(rows), np.asarray(envs)]
    # N = 6 valid entries, P(i) = p_i / 12; the rarest entry (p = 0.5) is surely in the batch, so
    # max w = (6 * 0.5 / 12)^-0.4 = 0.25^-0.4; e.g. p = 1: (0.5 / 0.25)^-0.4 = 2^-0.4 = 0.757858
    expected = (6 * p / 12) ** -beta / (6 * 0.5 / 12) ** -beta
    np.testing.assert_allclose(weights, expected, rtol=1e-6)
    np.testing.assert_allclose(weights[p == 1.0], 0.757858, rtol=1e-5)
    np.testing.assert_allclose(weights[p == 4.0], 8.0**-0.4, rtol=1e-6)   # 0.435275
    assert weights.max() == 1.0


def test_prioritized_weights_of_a_small_batch():
    # in a batch of 3 the max is over the batch only, so its rarest member gets weight 1
    _, (rows, envs), weights = sample(prioritized_buffer(), jax.random.key(8), batch_size=3, n_step=2,
                                      prioritized=True, beta=1.0)
    p = PRIORITY[np.asarray(rows), np.asarray(envs)]
    np.testing.assert_allclose(weights, p.min() / p, rtol=1e-6)    # beta = 1: (p_i / p_min)^-1


def test_new_rows_get_max_priority():
    buffer = replay_init(4, 2, ())
    buffer = buffer.replace(max_priority=jnp.float32(3.0))
    buffer = add(buffer, jnp.zeros(2), jnp.zeros(2), jnp.zeros(2), jnp.zeros(2), *NO_FLAGS)
    np.testing.assert_array_equal(buffer.priority, [[3.0, 3.0], [0.0, 0.0]])


def test_update_priorities_writes_the_right_entries_and_raises_max():
    buffer = prioritized_buffer()
    # alpha = 0.5, eps = 1: (|-3| + 1)^0.5 = 2 at (row 0, env 1);  (0.5 + 1)^0.5 at (row 2, env 0)
    index = (jnp.array([0, 2], jnp.int32), jnp.array([1, 0], jnp.int32))
    updated = jax.jit(replay_update_priorities)(buffer, index, jnp.array([-3.0, 0.5]), alpha=0.5, eps=1.0)
    expected = PRIORITY.copy()
    expected[0, 1], expected[2, 0] = 2.0, np.sqrt(1.5)
    np.testing.assert_allclose(updated.priority, expected, rtol=1e-7)
    assert float(updated.max_priority) == 2.0                  # was 1
    # a smaller error never lowers the running max; the next row written gets it
    updated = replay_update_priorities(updated, index, jnp.array([0.0, 0.0]), alpha=0.5, eps=1e-6)
    np.testing.assert_allclose(updated.priority[0, 1], 1e-3, rtol=1e-3)   # (1e-6)^0.5
    assert float(updated.max_priority) == 2.0
    updated = add(updated, jnp.zeros(2), jnp.zeros(2), jnp.zeros(2), jnp.zeros(2), *NO_FLAGS)
    np.testing.assert_array_equal(updated.priority[0], [2.0, 2.0])


# -- vmap over lanes ------------------------------------------------------------------------------------
LANES = 3


@jax.jit
def lane_buffer(scale):
    """STREAM with its obs and rewards times `scale` (traced) and priorities set from the rewards."""
    def write(buffer, i):
        obs = jnp.stack([i, 50.0 + i]) * scale
        reward = scale * jnp.stack([jnp.asarray(ENV0_REWARD, jnp.float32)[i.astype(int)],
                                    jnp.asarray(ENV1_REWARD, jnp.float32)[i.astype(int)]])
        flags = jnp.stack([i == 2, False]), jnp.stack([i == 4, False])
        action = jnp.stack([i.astype(jnp.int32) % 2, 1])
        next_obs = jnp.stack([10.0 + i, 20.0 + i]) * scale
        return replay_add(buffer, obs, action, reward, next_obs, *flags), None

    buffer, _ = jax.lax.scan(write, replay_init(16, 2, ()), jnp.arange(7.0))
    rows, envs = jnp.repeat(jnp.arange(7), 2), jnp.tile(jnp.arange(2), 7)
    # td = reward - 5.5 is never near 0, so every entry keeps a priority that gets drawn
    return replay_update_priorities(buffer, (rows, envs), buffer.reward[rows, envs] - 5.5)


@pytest.mark.parametrize("prioritized", [False, True])
def test_vmap_over_lanes_equals_each_lane(prioritized):
    scales = jnp.array([1.0, 2.0, 3.0])
    keys = jax.random.split(jax.random.key(9), LANES)
    buffers = jax.vmap(lane_buffer)(scales)
    assert buffers.reward.shape == (LANES, 8, 2)
    np.testing.assert_array_equal(buffers.reward[2, :7, 0], 3.0 * np.array(ENV0_REWARD))

    def run(buffer, key):
        return replay_sample(buffer, key, BATCH, n_step=3, gamma=0.5, prioritized=prioritized)

    lanes = jax.jit(jax.vmap(run))(buffers, keys)
    for lane in range(LANES):
        one = sample(lane_buffer(scales[lane]), keys[lane], batch_size=BATCH, n_step=3, gamma=0.5,
                     prioritized=prioritized)
        for got, want in zip(jax.tree.leaves(lanes), jax.tree.leaves(one)):
            np.testing.assert_allclose(got[lane], want, rtol=1e-6)
    # lane 0 is STREAM itself: its windows are the hand-written ones
    lane0 = jax.tree.map(lambda x: x[0], lanes)
    assert sampled_entries(lane0[0], lane0[1]) == STREAM_N3
    assert lanes[0].obs.shape == (LANES, BATCH) and lanes[2].shape == (LANES, BATCH)


def test_vmap_of_init_add_and_update():
    @jax.jit
    def lanes(obs, td):
        buffers = jax.vmap(lambda _: replay_init(8, 2, (3,)))(jnp.arange(LANES))
        flags = jnp.zeros((LANES, 2), bool)
        ones = jnp.ones((LANES, 2))
        buffers = jax.vmap(replay_add)(buffers, obs, ones, ones, obs, flags, flags)
        index = (jnp.zeros((LANES, 1), jnp.int32), jnp.array([[0], [1], [0]], jnp.int32))
        update = jax.vmap(lambda b, i, t: replay_update_priorities(b, i, t, alpha=1.0, eps=1.0))
        return buffers, update(buffers, index, td)

    obs = jnp.arange(LANES * 2 * 3, dtype=jnp.float32).reshape(LANES, 2, 3)
    added, updated = lanes(obs, jnp.array([[3.0], [8.0], [0.0]]))
    assert added.obs.shape == (LANES, 4, 2, 3) and added.position.shape == (LANES,)
    np.testing.assert_array_equal(added.obs[:, 0], obs)
    np.testing.assert_array_equal(added.position, [1, 1, 1])
    # alpha = 1, eps = 1: |3| + 1 = 4 at (0, env 0) of lane 0, 8 + 1 = 9 at (0, env 1) of lane 1
    np.testing.assert_array_equal(updated.priority[:, 0], [[4.0, 1.0], [1.0, 9.0], [1.0, 1.0]])
    np.testing.assert_array_equal(updated.max_priority, [4.0, 9.0, 1.0])
