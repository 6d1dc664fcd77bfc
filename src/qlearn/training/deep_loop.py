"""The deep agents' compiled loop: one iteration is `train_frequency` steps of `num_envs`
parallel envs, then `gradient_steps` gradient steps; a block is whole iterations.

The tabular loop (`qlearn.training.tabular_loop.make_step`) learns after every env step. A deep agent learns
every `train_frequency` steps, and that schedule is written into the program's structure (an inner
scan over env steps, then a loop over gradient steps) rather than tested with `lax.cond` at every
step: under `vmap` a cond on a per-lane counter runs both branches, so every step would pay for a
gradient step.

A lane of a deep agent holds `E = num_envs` envs: `env_state` [E], `obs` [E, *obs_shape],
`action` [E] (the last actions), `episode_totals` [E, 3].
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.agents.base import Transition
import qlearn.agents.dqn as dqn_lib
from qlearn.agents.dqn import DQNAgent
from qlearn.agents.pqn import PQNAgent
from qlearn.envs.core import NO_TIME_LIMIT
from qlearn.training.config import BLOCK_STEPS
from qlearn.training.lanes import LANE_AXIS, Lane, episode_bookkeeping, record_block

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


def learn_round(agent, state, active, update_noise=None):
    """One lane's learning after an iteration's env steps: the target update, then
    `gradient_steps` gradient steps, held back unless `active`.

    `update_noise` [G, agent.update_noise_size] are the uniforms each step samples its batch
    with; None (the host loop) lets each step draw them from the state's key.
    """
    state = agent.update_target(state)
    if update_noise is None and agent.config.gradient_steps == 1:
        # No loop around one step: inside one, XLA's CPU backend ran a Nature CNN step 8x slower.
        return agent.update(state, active)
    if update_noise is None:
        return jax.lax.fori_loop(0, agent.config.gradient_steps, lambda _, s: agent.update(s, active), state)
    steps = lambda s: jax.lax.scan(lambda s, u: (agent.update(s, active, u), None), s, update_noise)[0]  # noqa: E731
    if not getattr(agent, "skips_idle_rounds", False):
        return steps(state)
    # A gradient step that is not `ready` changes nothing, so a round in which no lane is ready
    # (before `learning_starts`: half of TD3's Pendulum budget) is skipped outright.
    return jax.lax.cond(any_lane(agent.ready(state, active)), steps, lambda s: s, state)


def any_lane(flag: jax.Array) -> jax.Array:
    """`flag` or-ed over the lanes vmapped along LANE_AXIS (an unbatched bool, on which `lax.cond`
    really branches: under vmap a batched predicate runs both branches); `flag` itself outside."""
    try:
        return jax.lax.pmax(flag.astype(jnp.int32), LANE_AXIS) > 0
    except NameError:  # a single lane runs unbatched (`make_chunk`)
        return flag


def act_uniforms(agent, noise: jax.Array, env_noise: int) -> jax.Array:
    """The uniforms `agent.act` takes out of an env step's noise [E, env_noise + agent.noise_size]:
    the last one (a DQN's epsilon-greedy draw, [E]), or an actor-critic's [E, *act_noise_shape]."""
    shape = getattr(agent, "act_noise_shape", None)
    return noise[:, -1] if shape is None else noise[:, env_noise:].reshape(noise.shape[0], *shape)


def first_actions(agent) -> jax.Array:
    """[E] int32 zeros (a DQN's action indices), or [E, *act_noise_shape] float32 (continuous actions)."""
    shape = getattr(agent, "act_noise_shape", None)
    if shape is None:
        return jnp.zeros(agent.num_envs, jnp.int32)
    return jnp.zeros((agent.num_envs, *shape), jnp.float32)


def make_iteration(env, agent, episodes: int, steps: int | None) -> Callable:
    """`iteration(lane, noise, reset_states, update_noise, params) -> (lane, rows)`.

    `noise` [F, E, env.noise_size + agent.noise_size] are the uniforms of the F env steps (the
    agent's share of each env step picks its action, see `act_uniforms`); `reset_states` [F, E] the start states an ending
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
        action = act(lane.agent, lane.obs, act_uniforms(agent, noise, env_noise))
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


def start_lane(env, agent, agent_state, params, key: jax.Array, act_key=None):
    """(env_state [E], obs [E, ...], action [E], episode_totals [E, 3]) at the start of training
    (the first actions are chosen by the first iteration, so `agent_state` and `act_key` go unused)."""
    del agent_state, act_key
    keys = jax.random.split(key, agent.num_envs)
    obs, env_state = jax.vmap(lambda k: env.reset(k, params))(keys)
    return env_state, obs, first_actions(agent), jnp.zeros((agent.num_envs, 3), jnp.float32)


def make_block(env, agent, episodes: int, steps: int | None) -> Callable:
    """`run_block(lane, params) -> lane` for a deep agent: whole iterations (`make_iteration`)."""
    iteration = make_iteration(env, agent, episodes, steps)
    n_iterations = iterations_per_block(agent, BLOCK_STEPS)
    shape = (n_iterations, agent.config.train_frequency, agent.num_envs)
    n_noise = env.noise_size + agent.noise_size

    updates_shape = (n_iterations, agent.config.gradient_steps, agent.update_noise_size)

    def run_block(lane: Lane, params) -> Lane:
        key, block_key, update_key = jax.random.split(jax.random.wrap_key_data(lane.key_data), 3)
        flat = jax.random.uniform(block_key, (n_noise, int(np.prod(shape)))).T  # step-minor, as below
        resets = jax.vmap(lambda u: env.reset_env(u[:env.noise_size], params))(flat)
        noise = flat.reshape(*shape, n_noise)
        resets = jax.tree.map(lambda x: x.reshape(*shape, *x.shape[1:]), resets)
        update_noise = jax.random.uniform(update_key, updates_shape[::-1]).T  # step-minor likewise
        episodes_before = lane.episodes_done
        lane = lane.replace(key_data=jax.random.key_data(key))
        lane, rows = jax.lax.scan(lambda ln, xs: iteration(ln, *xs, params), lane, (noise, resets, update_noise))
        return lane.replace(metrics=record_block(lane.metrics, episodes_before, rows.reshape(-1, rows.shape[-1])))

    return run_block


def block_steps(agent) -> int:
    """Env steps of one block: the whole iterations closest to BLOCK_STEPS."""
    return iterations_per_block(agent, BLOCK_STEPS) * steps_per_iteration(agent)


def chunk_length(config) -> int:
    """Env steps per lane of a full chunk: `eval_every` when the agent evaluates on its own schedule
    (so every chunk ends in an evaluation), else `chunk_steps`."""
    return config.eval_every if config.eval_every is not None else config.chunk_steps


def lane_stats(before, after) -> dict[str, jax.Array]:
    """Per-chunk numbers of one deep lane: counters, exploration rate and the latest loss (the state
    before the chunk is not read: the host loop has donated it)."""
    del before
    return {"step": after.step, "episode": after.episode, "epsilon": after.epsilon(after.step, after.episode),
            "loss": after.loss}


def structures(config) -> list | None:
    """One TrainConfig per combination of the structural `dqn` fields a grid lists (`hidden`,
    `dueling`, ...; see `qlearn.agents.dqn_config.structural_grid`), or None: one program."""
    dqns = None if config.dqn is None else dqn_lib.structural_grid(config.dqn)
    return None if dqns is None else [dataclasses.replace(config, dqn=dqn) for dqn in dqns]


def exploration_fraction(config, point: dict[str, Any]) -> float:
    """The share of the step budget over which the point's epsilon falls linearly (a grid may
    list `exploration_fraction`: each lane's schedule then has its own rate)."""
    return point.get("exploration_fraction", config.dqn_config().exploration_fraction)


def program_options(config, points: list[dict[str, Any]]) -> dict[str, Any]:
    """`n_step_window`: the largest n_step of a grid over it, so that every point's agent makes
    the same program (None when all points share one n_step: a static length, as a single run)."""
    n_steps = {p.get("n_step", config.dqn_config().n_step) for p in points}
    return {"n_step_window": max(n_steps) if len(n_steps) > 1 else None}


def build_agent(config, point: dict[str, Any], epsilon, spec=None, network=None, n_step_window=None) -> DQNAgent:
    """The deep agent of one grid point (a `PQNAgent` for pqn): its numeric `dqn` fields as the point gives them
    (`network`: a user's own Flax module or `KerasQNetwork` instead of the built-in one;
    `n_step_window`: see `program_options`)."""
    agent_class = PQNAgent if config.algo == "pqn" else DQNAgent
    return agent_class(config=dqn_lib.point_config(config.dqn_config(), point), spec=spec, gamma=point["gamma"],
                    epsilon=epsilon, steps=config.steps, network=network, tie_break=config.tie_break,
                    rule=config.algo, n_step_window=n_step_window)


def lane_numbers(config, agents: list[DQNAgent]):
    """[L] the agents' numbers (`DQNNumbers`) lane by lane: grid point major, `config.seeds` each."""
    return dqn_lib.stack_numbers(agents, config.seeds)


def summary_extras(config, result) -> dict[str, Any]:
    """A deep run's extras in summary.json: its budget and preset, and what the evaluations during
    training found."""
    best = result.best_return
    return {
        "steps": config.steps, "preset": config.preset,
        "best_eval_return": None if best is None else best.astype(float).tolist(),
        "solved_step": None if result.solved_step is None else result.solved_step.astype(int).tolist(),
        "solved_seconds": None if result.solved_seconds is None else
        [None if np.isnan(x) else float(x) for x in result.solved_seconds],
    }
