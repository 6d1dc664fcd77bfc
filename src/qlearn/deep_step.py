"""One iteration of a deep agent in the compiled loop: `train_frequency` steps of `num_envs`
parallel envs, then `gradient_steps` gradient steps.

The tabular loop (`qlearn.training.make_step`) learns after every env step. A deep agent learns
every `train_frequency` steps, and that schedule is written into the program's structure (an inner
scan over env steps, then a loop over gradient steps) rather than tested with `lax.cond` at every
step: under `vmap` a cond on a per-lane counter runs both branches, so every step would pay for a
gradient step.

A lane of a deep agent holds `E = num_envs` envs: `env_state` [E], `obs` [E, *obs_shape],
`action` [E] (the last actions), `episode_totals` [E, 3].
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from qlearn.agents import Transition
from qlearn.envs.core import NO_TIME_LIMIT

# "No step budget": the largest int32 step counter, as for "no time limit".
NO_STEP_LIMIT = NO_TIME_LIMIT


def steps_per_iteration(agent) -> int:
    """Env steps one iteration takes (all envs of a lane)."""
    return agent.config.train_frequency * agent.num_envs


def iterations_per_block(agent, block_steps: int) -> int:
    """Iterations in a block of about `block_steps` env steps (at least one)."""
    return max(1, block_steps // steps_per_iteration(agent))


def is_active(lane, episodes: int, steps: int | None):
    """bool: the lane still has budget (episodes and env steps)."""
    limit = NO_STEP_LIMIT if steps is None else steps
    return (lane.episodes_done < episodes) & (lane.agent.step < limit)


def episode_bookkeeping(totals, mask, reward, penalty, terminated, truncated, success, finished, done):
    """A step's share of the episode metrics, for one env ([3] totals) or several ([E, 3]).

    Returns `(totals, row)`: the running return, length and penalties to carry on (zeroed where
    the episode ended), and the METRIC_COLUMNS of the episode so far followed by whether it
    ended here in an active lane ([7] or [E, 7]; `training.record_block` files the ended rows).
    """
    step_totals = jnp.stack([reward, jnp.ones_like(reward), penalty.astype(jnp.float32)], axis=-1)
    totals = totals + jnp.expand_dims(mask, -1) * step_totals
    row = jnp.stack([totals[..., 0], totals[..., 1], terminated, truncated, totals[..., 2], success, finished],
                    axis=-1).astype(jnp.float32)
    return totals * jnp.expand_dims(1.0 - done.astype(jnp.float32), -1), row


def learn_round(agent, state, active, update_noise=None):
    """One lane's learning after an iteration's env steps: the target update, then
    `gradient_steps` gradient steps, held back unless `active`.

    `update_noise` [G, agent.update_noise_size] are the uniforms each step samples its batch
    with; None (the host loop) lets each step draw them from the state's key.
    """
    state = agent.update_target(state)
    if update_noise is None:
        return jax.lax.fori_loop(0, agent.config.gradient_steps, lambda _, s: agent.update(s, active), state)
    return jax.lax.scan(lambda s, u: (agent.update(s, active, u), None), state, update_noise)[0]


def make_iteration(env, agent, episodes: int, steps: int | None) -> Callable:
    """`iteration(lane, noise, reset_states, update_noise, params) -> (lane, rows)`.

    `noise` [F, E, env.noise_size + 1] are the uniforms of the F env steps (the last one of each
    env step picks the epsilon-greedy action); `reset_states` [F, E] the start states an ending
    episode moves to; `update_noise` [G, agent.update_noise_size] the uniforms each gradient
    step samples its batch with. `rows` [F, E, 7] are METRIC_COLUMNS and the finished flag, as
    in the tabular step.
    """
    env_noise = env.noise_size
    n_envs = agent.num_envs
    act = jax.vmap(agent.act, in_axes=(None, 0, 0))
    env_step = jax.vmap(env.step_with_reset, in_axes=(0, 0, 0, None, 0))

    def one_env_step(lane, noise, reset_state, params):
        active = is_active(lane, episodes, steps)
        mask = jnp.full(n_envs, active.astype(jnp.float32))
        action = act(lane.agent, lane.obs, noise[:, -1])
        next_obs, env_state, reward, terminated, truncated, info = env_step(
            noise[:, :env_noise], lane.env_state, action, params, reset_state)
        done = terminated | truncated
        transition = Transition(obs=lane.obs, action=action, reward=reward, next_obs=info["final_observation"],
                                terminated=terminated, truncated=truncated,
                                next_action=jnp.full(n_envs, -1, jnp.int32), mask=mask)
        agent_state = agent.observe(lane.agent, transition)
        totals, rows = episode_bookkeeping(lane.episode_totals, mask, reward, info["penalty"], terminated,
                                           truncated, info["success"], active & done, done)
        lane = lane.replace(agent=agent_state, env_state=env_state, obs=next_obs, action=action,
                            episode_totals=totals)
        return lane, rows

    def iteration(lane, noise, reset_states, update_noise, params):
        active = is_active(lane, episodes, steps)  # learns after the steps it was active for
        lane, rows = jax.lax.scan(lambda ln, xs: one_env_step(ln, *xs, params), lane, (noise, reset_states))
        return lane.replace(agent=learn_round(agent, lane.agent, active, update_noise)), rows

    return iteration


def initial_deep_lane_parts(env, agent, params, key: jax.Array):
    """(env_state [E], obs [E, ...], action [E], episode_totals [E, 3]) at the start of training."""
    keys = jax.random.split(key, agent.num_envs)
    obs, env_state = jax.vmap(lambda k: env.reset(k, params))(keys)
    return env_state, obs, jnp.zeros(agent.num_envs, jnp.int32), jnp.zeros((agent.num_envs, 3), jnp.float32)
