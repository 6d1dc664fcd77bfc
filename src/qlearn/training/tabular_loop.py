"""The tabular agents' compiled step: act -> env.step (auto-resets) -> learn -> this episode's metrics row.

A lane trains for exactly `episodes` episodes and then idles (its transitions get mask 0) until
the slowest lane is done, so every seed sees the same number of episodes, as in the book's loop.
Steps run in blocks of `BLOCK_STEPS`, each on uniforms drawn at once for the whole block.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from qlearn.agents import make_agent
from qlearn.agents import random as random_agent
from qlearn.agents.base import Transition
from qlearn.training.config import BLOCK_STEPS
from qlearn.training.lanes import Lane, episode_bookkeeping, record_block


def make_step(env, agent, episodes: int) -> Callable:
    """The per-step function `(lane, noise, reset_state, params) -> (lane, row)`.

    `noise` [env.noise_size + agent.noise_size] are the step's uniforms; `reset_state` is the
    start state the env moves to if the episode ends (drawn ahead for the block, from the same
    uniforms `env.step_with_noise` would use).

    `row` [7] is the current episode's METRIC_COLUMNS so far and whether the episode ended at
    this step in an active lane: `record_block` files the finished rows.
    """
    env_noise = env.noise_size

    def step(lane: Lane, noise: jax.Array, reset_state, params) -> Lane:
        active = lane.episodes_done < episodes
        mask = active.astype(jnp.float32)
        u_env, u_agent = noise[:env_noise], noise[env_noise:]
        next_obs, env_state, reward, terminated, truncated, info = env.step_with_reset(
            u_env, lane.env_state, lane.action, params, reset_state)
        final_obs = info["final_observation"]
        done = terminated | truncated
        transition = Transition(obs=lane.obs, action=lane.action, reward=reward, next_obs=final_obs,
                                terminated=terminated, truncated=truncated,
                                next_action=jnp.int32(-1), mask=mask)
        if agent.needs_next_action:  # SARSA: pick A' in S' before updating Q(S, A)
            final_action = agent.act(lane.agent, final_obs, u_agent[0])
            agent_state = agent.learn(lane.agent, transition.replace(next_action=final_action))
            reset_action = agent.act(agent_state, next_obs, u_agent[1])
            next_action = jnp.where(done, reset_action, final_action)
        else:
            agent_state = agent.learn(lane.agent, transition, u_agent[-1])
            next_action = agent.act(agent_state, next_obs, u_agent[0])

        totals, row = episode_bookkeeping(lane.episode_totals, mask, reward, info["penalty"], terminated,
                                         truncated, info["success"], active & done, done)
        lane = Lane(
            agent=agent_state, env_state=env_state, obs=next_obs, action=next_action,
            episode_totals=totals, metrics=lane.metrics, key_data=lane.key_data,
        )
        return lane, row

    return step


def make_block(env, agent, episodes: int, steps: int | None = None) -> Callable:
    """`run_block(lane, params) -> lane`: BLOCK_STEPS tabular steps on pre-drawn uniforms (a tabular
    agent has an episode budget only: `steps` is the deep kind's)."""
    del steps
    step = make_step(env, agent, episodes)
    n_noise = env.noise_size + agent.noise_size

    def run_block(lane: Lane, params) -> Lane:
        key, block_key = jax.random.split(jax.random.wrap_key_data(lane.key_data))
        # Drawn step-minor ([n_noise, BLOCK_STEPS]) and transposed: a short trailing axis makes
        # the vmapped generator several times slower on CPU.
        noise = jax.random.uniform(block_key, (n_noise, BLOCK_STEPS), jnp.float32).T
        resets = jax.vmap(lambda u: env.reset_env(u[:env.noise_size], params))(noise)
        episodes_before = lane.episodes_done
        lane = lane.replace(key_data=jax.random.key_data(key))
        lane, rows = jax.lax.scan(lambda ln, xs: step(ln, *xs, params), lane, (noise, resets))
        return lane.replace(metrics=record_block(lane.metrics, episodes_before, rows))

    return run_block


def start_lane(env, agent, agent_state, params, reset_key, act_key):
    """(env_state, obs, first action, [3] zero totals) of a fresh tabular lane."""
    obs, env_state = env.reset(reset_key, params)
    action = agent.act(agent_state, obs, jax.random.uniform(act_key, (), jnp.float32))
    return env_state, obs, action, jnp.zeros(3, jnp.float32)


def counter_stats(before, after) -> dict[str, jax.Array]:
    """A lane's per-chunk counters: env steps and episodes (all the random agent has)."""
    del before
    return {"step": after.step, "episode": after.episode}


def lane_stats(before, after) -> dict[str, jax.Array]:
    """Per-chunk numbers of one tabular lane: its counters, exploration and learning rates, and max |dQ|."""
    stats = counter_stats(before, after)
    change = jnp.abs(after.values() - before.values()).max()
    stats.update(max_abs_dq=change, epsilon=after.epsilon(after.step, after.episode),
                 alpha=after.alpha(after.step, after.episode))
    return stats


def build_agent(config, point: dict[str, Any], epsilon, spec=None, network=None):
    """The tabular agent (or the random baseline) of one grid point; `spec` and `network` are the
    deep kind's."""
    del spec, network
    if config.algo == "random":
        return random_agent()
    return make_agent(
        config.algo, alpha=point["alpha"], gamma=point["gamma"], epsilon=epsilon,
        temperature=point["temperature"], exploration=config.exploration,
        initial_q=float(point["initial_q"]), tie_break=config.tie_break, q_dtype=config.q_dtype,
    )
