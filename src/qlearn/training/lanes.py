"""A lane (one grid point x one seed) and its whole training state, how lanes start, and what they record.

Lanes are ordered grid point major: lane `p * seeds + i` is grid point `p`, seed `i`; the seeds
of every grid point are the same (common random numbers).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.cache import programs
from qlearn.errors import QlearnError
from qlearn.training.config import METRIC_COLUMNS, TrainConfig

# The name of the axis a chunk vmaps its lanes along (`qlearn.training.chunks.make_chunk`).
LANE_AXIS = "vmapped_lanes"


# -- the compiled program ------------------------------------------------------------------------
@struct.dataclass
class Lane:
    """The whole training state of one lane (grid point x seed); a chunk maps Lane -> Lane.

    Attributes:
        agent: the agent state (Q-table, hyperparameters, counters).
        env_state: the env state; obs: the current observation; action: the action chosen for it.
        episode_totals: [3] float32 running return, length and penalties of the current episode
            (one array, so a step updates them with one operation).
        metrics: [episodes, 6] float32 rows of METRIC_COLUMNS, one per finished episode.
        key_data: uint32 raw PRNG key (raw so that a checkpoint is plain arrays).
    """

    agent: Any
    env_state: Any
    obs: jax.Array
    action: jax.Array
    episode_totals: jax.Array
    metrics: jax.Array
    key_data: jax.Array

    @property
    def episodes_done(self) -> jax.Array:
        """int32 episodes finished; the lane idles once this reaches the budget. It is the
        agent's own episode counter (which counts only while the lane is active): keeping a
        second counter cost the compiled step an operation."""
        return self.agent.episode


def init_lane(env, agent, kind, params, key: jax.Array, episodes: int, agent_state=None, numbers=None) -> Lane:
    """A lane at the start of training (`agent_state`: a fresh state made beforehand, else made
    here, from the lane's `numbers` when its kind has them, see `AgentKind.lane_numbers`).

    `episodes` is the number of metric rows (the episode budget); `kind` the agent's kind
    (`qlearn.training.kinds`), whose `start_lane` makes its env state, obs and first action (a
    deep agent's lane holds its `num_envs` envs side by side, see `qlearn.training.deep_loop`).
    """
    key, reset_key, agent_key, act_key = jax.random.split(key, 4)
    if agent_state is None:
        agent_state = agent.init(agent_key, env.spec) if numbers is None else agent.init(agent_key, env.spec, numbers)
    env_state, obs, action, totals = kind.start_lane(env, agent, agent_state, params, reset_key, act_key)
    return Lane(
        agent=agent_state, env_state=env_state, obs=obs, action=action, episode_totals=totals,
        metrics=jnp.zeros((episodes, len(METRIC_COLUMNS)), jnp.float32),
        key_data=jax.random.key_data(key),
    )


def lane_keys(config: TrainConfig, n_points: int) -> jax.Array:
    """[n_points * seeds] the lanes' keys: grid point major, the same seeds at every point."""
    return jnp.tile(jax.random.split(jax.random.key(config.seed), config.seeds), n_points)


def initial_agent_states(config: TrainConfig, env, agents, kind):
    """Fresh agent states [L] of every lane (grid point major, seed minor), from the same agent
    keys `init_lane` splits off each lane's key; `kind`: the agents' kind (`AgentKind`)."""
    agent_keys = jax.vmap(lambda k: jax.random.split(k, 4)[2])(lane_keys(config, 1))  # [seeds]
    numbers = stacked_points(kind.lane_numbers, config, agents)
    if numbers is not None:
        # One compiled init for every lane, the points' numbers as its inputs.
        init = jax.jit(jax.vmap(lambda k, n: agents[0].init(k, env.spec, n)))
        return init(jnp.tile(agent_keys, len(agents)), numbers)
    return stacked_points(stack, [jax.vmap(lambda k: a.init(k, env.spec))(agent_keys) for a in agents])


def initial_lanes(config: TrainConfig, env, agents, kind) -> Lane:
    """Every lane at the start of training: grid point major, seeds as common random numbers."""
    params = env.default_params
    keys = lane_keys(config, len(agents))
    numbers = stacked_points(kind.lane_numbers, config, agents)
    if numbers is not None:
        # One compile that makes the networks and the lanes of every grid point together (two
        # cost seconds more); the points' numbers are its inputs.
        start = jax.vmap(lambda k, n: init_lane(env, agents[0], kind, params, k, config.episodes, numbers=n))
        return programs.compiled("start_lanes", start, (keys, numbers),
                                 structure=(env, agents[0], kind.name, params, config.episodes),
                                 compiler_options=programs.light_compiler_options())(keys, numbers)
    # The agent states are made outside the compiled function and passed in, so one compiled
    # program starts the lanes of every grid point (a jit per point cost ~2.5 s each on Taxi).
    agent_states = initial_agent_states(config, env, agents, kind)
    start = jax.vmap(lambda k, s: init_lane(env, agents[0], kind, params, k, config.episodes, s))
    # Called once a run: compiled at LLVM level 1 (`light_compiler_options`: the same bytes, about 40%
    # less compile for every kind of lane).
    return programs.compiled("start_lanes", start, (keys, agent_states),
                             structure=(env, agents[0], kind.name, params, config.episodes),
                             compiler_options=programs.light_compiler_options())(keys, agent_states)


def stacked_points(stack_fn, *args):
    """`stack_fn(*args)`, which stacks the grid points' pytrees: a mismatch (schedules of unequal
    kinds) as one sentence."""
    try:
        return stack_fn(*args)
    except ValueError as error:
        raise QlearnError(f"These grid points cannot train together ({error}); keep schedules of one kind.") from None


def stack(trees: list) -> Any:
    """Stack pytrees of equal structure along a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.concatenate(xs) if xs[0].ndim else jnp.stack(xs), *trees)


def episode_bookkeeping(totals, mask, reward, penalty, terminated, truncated, success, finished, done):
    """A step's share of the episode metrics, for one env ([3] totals) or several ([E, 3]).

    Returns `(totals, row)`: the running return, length and penalties to carry on (zeroed where
    the episode ended), and the METRIC_COLUMNS of the episode so far followed by whether it
    ended here in an active lane ([7] or [E, 7]; `record_block` files the ended rows).
    """
    step_totals = jnp.stack([reward, jnp.ones_like(reward), penalty.astype(jnp.float32)], axis=-1)
    totals = totals + jnp.expand_dims(mask, -1) * step_totals
    row = jnp.stack([totals[..., 0], totals[..., 1], terminated, truncated, totals[..., 2], success, finished],
                    axis=-1).astype(jnp.float32)
    return totals * jnp.expand_dims(1.0 - done.astype(jnp.float32), -1), row


def record_block(metrics: jax.Array, episodes_before: jax.Array, rows: jax.Array) -> jax.Array:
    """File a block's finished episodes into `metrics` [episodes, 6].

    Rows come out of the scan ([B, 7]: METRIC_COLUMNS and a finished flag) rather than being
    written into `metrics` step by step: for vmapped lanes a per-step write is a scatter, and one
    scatter per block is far cheaper. Episode k of the block goes to row `episodes_before + k`.
    """
    finished = rows[:, -1] > 0
    index = episodes_before + jnp.cumsum(finished) - 1
    index = jnp.where(finished, index, metrics.shape[0])  # out of bounds: dropped
    return metrics.at[index].set(rows[:, :-1], mode="drop")


def recent_mean_return(lanes: Lane, window: int = 100) -> jax.Array:
    """[L] mean return of each lane's last `window` finished episodes (nan before the first)."""
    def one(lane: Lane):
        index = jnp.arange(lane.metrics.shape[0])
        finished = (index < lane.episodes_done) & (index >= lane.episodes_done - window)
        total = jnp.sum(jnp.where(finished, lane.metrics[:, 0], 0.0))
        return total / jnp.sum(finished)
    return jax.vmap(one)(lanes)


def target_return_reached(config: TrainConfig, spec, returns):
    """`summarise(result) -> bool` of a tabular run: True once every lane's mean return over its last
    100 episodes reaches `config.target_return` (never without one). `spec` and `returns` are the
    deep kind's (`GreedyEvaluations`); a Q-table is judged on its training episodes."""
    del spec, returns

    def summarise(result) -> bool:
        if config.target_return is None:
            return False
        return bool(np.all(np.asarray(recent_mean_return(result.lanes)) >= config.target_return))

    return summarise
