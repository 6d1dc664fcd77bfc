"""A chunk: a run of blocks as one call of the compiled program, and how lanes split across devices.

Between chunks the host shows progress, checkpoints and checks the early-stop target; the chunk's
input is the whole training state, so a resumed run continues to the same numbers. On a CPU with
several cores the lanes are split across XLA host devices (one per core, see `qlearn/__init__.py`),
which runs them in parallel.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.cache import programs
from qlearn.training.config import BLOCK_STEPS, TrainConfig
from qlearn.training.lanes import LANE_AXIS, Lane


def make_chunk(env, agent, kind, episodes: int, chunk_steps: int, steps: int | None = None) -> Callable:
    """`chunk(lanes, params, blocks) -> (lanes, stats)`: advance every lane by `blocks` blocks of
    `kind.block_steps(agent)` steps (a traced count, so a shorter last chunk needs no new compile;
    by default `chunk_steps` worth). `kind` is the agent's kind (`qlearn.training.kinds`), whose
    `make_block` is the block and `lane_stats` the per-chunk numbers; `steps` is a step budget.

    `lanes` is a batched `Lane` [L]; `stats` holds per-lane `epsilon`, `alpha` and `max_abs_dq`
    (the largest change of any Q-value during the chunk, a convergence measure), or a deep
    agent's `epsilon` and `loss`.
    """
    n_blocks = max(1, -(-chunk_steps // kind.block_steps(agent)))
    run_block = kind.make_block(env, agent, episodes, steps)
    lane_stats = kind.lane_stats

    def run_lane(lane: Lane, params, blocks):
        start = lane.agent
        lane = jax.lax.fori_loop(0, blocks, lambda _, ln: run_block(ln, params), lane)
        return lane, lane_stats(start, lane.agent)

    batched = jax.vmap(run_lane, in_axes=(0, None, None), axis_name=LANE_AXIS)

    def run_lanes(lanes: Lane, params, blocks=n_blocks):
        # A batch of one runs unbatched: vmapped indexing turns each table lookup into a general
        # gather, which made a single seed 20x slower than the plain loop.
        if jax.tree.leaves(lanes)[0].shape[0] == 1:
            squeeze = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
            return jax.tree.map(lambda x: x[None], run_lane(squeeze(lanes), params, blocks))
        return batched(lanes, params, blocks)

    return run_lanes


def blocks_for_next_chunk(config: TrainConfig, done: np.ndarray, before: np.ndarray | None, blocks: int,
                          block: int = BLOCK_STEPS, steps_done: np.ndarray | None = None,
                          chunk_steps: int | None = None) -> int:
    """Blocks the next chunk runs: a full chunk, or, near the end, about what the slowest lane
    still needs (its remaining episodes at the last chunk's steps per episode, plus a margin;
    or its remaining steps under a step budget), so finished lanes idle for less. The numbers
    trained are the same either way: blocks are the unit of randomness, chunks only decide when
    the host looks.

    Args:
        done: [L] episodes finished after the last chunk; before: [L] before it (None at the
            start); blocks: the blocks the last chunk ran; block: env steps per block;
            steps_done: [L] env steps taken so far (used with `config.steps`); chunk_steps: env
            steps per lane of a full chunk (the kind's `chunk_length`; default `config.chunk_steps`).
    """
    full = max(1, -(-(chunk_steps or config.chunk_steps) // block))
    if config.steps is not None and steps_done is not None:
        remaining_steps = int(config.steps - np.min(steps_done))
        full = int(np.clip(-(-remaining_steps // block), 1, full))
    remaining = config.episodes - done
    if before is None or not np.any(remaining > 0):
        return full
    gained = (done - before)[remaining > 0]
    if np.any(gained <= 0):
        return full
    steps_per_episode = blocks * block / gained
    needed = float(np.max(remaining[remaining > 0] * steps_per_episode)) * 1.1 + block / 2
    return int(np.clip(np.ceil(needed / block), 1, full))


def _lane_split(n_lanes: int):
    """(the mesh that splits lanes across the CPU devices, or None; lanes of padding per chunk).

    Lanes split evenly across the devices; a count that does not divide (5 seeds on 2 cores) is
    padded with copies of the first lanes inside the chunk program, whose results are dropped.
    One device running all 5 seeds of a DQN took 2.2x as long per step as two devices running 3
    each (the padding costs compile time: 6.0 s against 4.4 s for 6 seeds). A single lane stays
    on one device: padding it would only duplicate its work.
    """
    devices = jax.local_devices()
    if len(devices) < 2 or n_lanes < 2 or devices[0].platform != "cpu":
        return None, 0
    from jax.sharding import Mesh

    return Mesh(np.array(devices), ("lanes",)), -n_lanes % len(devices)


def _lane_sharding(n_lanes: int):
    """Where the lanes live between chunks: split across the devices, replicated when padded, or None."""
    mesh, pad = _lane_split(n_lanes)
    if mesh is None:
        return None
    from jax.sharding import NamedSharding, PartitionSpec as P

    return NamedSharding(mesh, P() if pad else P("lanes"))


def place_lanes(lanes: Lane) -> Lane:
    """The lanes where the compiled programs expect them: split across the CPU devices, or as they are."""
    sharding = _lane_sharding(int(lanes.episodes_done.shape[0]))
    return lanes if sharding is None else jax.device_put(lanes, sharding)


def compile_chunk(env, agent, kind, episodes: int, chunk_steps: int, lanes: Lane, params, steps: int | None = None):
    """The compiled chunk program for these lanes, with the lanes placed where it expects them."""
    n_lanes = int(lanes.episodes_done.shape[0])
    chunk = split_lanes(make_chunk(env, agent, kind, episodes, chunk_steps, steps), n_lanes)
    # No buffer donation: the lanes of the last finished chunk must stay readable, so Ctrl-C
    # during a chunk can still save them.
    lanes = place_lanes(lanes)
    compiled = programs.compiled("chunk", chunk, (lanes, params, jnp.int32(1)),
                                 structure=(env, agent, kind.name, episodes, chunk_steps, steps))
    return compiled, lanes


def split_lanes(chunk: Callable, n_lanes: int) -> Callable:
    """`chunk(lanes, params, blocks)` with its lanes split across the CPU devices (`_lane_split`);
    unchanged on one device. When n_lanes does not divide, the first lanes are repeated as
    padding inside the program and every output is cut back to n_lanes."""
    mesh, pad = _lane_split(n_lanes)
    if mesh is None:
        return chunk
    from jax.sharding import PartitionSpec as P

    sharded = jax.shard_map(chunk, mesh=mesh, in_specs=(P("lanes"), P(), P()), out_specs=P("lanes"),
                            check_vma=False)
    if not pad:
        return sharded

    def padded(lanes, params, blocks):
        lanes = jax.tree.map(lambda x: jnp.concatenate([x, x[:pad]]), lanes)
        return jax.tree.map(lambda x: x[:n_lanes], sharded(lanes, params, blocks))

    return padded


def chunk_entry(stats: dict, episodes_done: np.ndarray, seconds: float) -> dict[str, Any]:
    """One JSON-friendly row of the chunk log (lane means, and the max of max |dQ|)."""
    entry = {"seconds": seconds, "episodes_done_min": int(episodes_done.min()),
             "episodes_done_mean": float(episodes_done.mean()), "steps": int(np.asarray(stats["step"]).sum())}
    for name in ("epsilon", "alpha", "temperature"):  # temperature: SAC's entropy weight
        if name in stats:
            entry[name] = float(np.mean(stats[name]))
    if "max_abs_dq" in stats:
        entry["max_abs_dq"] = float(np.max(stats["max_abs_dq"]))
        entry["max_abs_dq_per_lane"] = np.asarray(stats["max_abs_dq"]).astype(float).tolist()
    return entry
