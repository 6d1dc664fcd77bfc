"""The host-side loop: the same compiled agent functions on any discrete Gymnasium env.

Environments that have no native JAX version are stepped in Python, one `gymnasium.Env` per
lane; acting and learning run as jitted, vmapped agent functions over all lanes at once. The
result has the same form as the compiled loop's (`TrainResult` with `Lane` arrays), so runs,
evaluation and the CLI treat both paths alike. It is slower, not different: the order of act,
step and learn is the one in `qlearn.training.tabular_loop.make_step`.
"""

from __future__ import annotations

import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

import qlearn.timings as timings
from qlearn.agents.base import Transition
from qlearn.training.chunks import chunk_entry
from qlearn.training.config import METRIC_COLUMNS
from qlearn.training.host_envs import episode_success, lane_envs
from qlearn.training.lanes import Lane, initial_agent_states
from qlearn.training.result import TrainResult


class HostLanes:
    """Batched, jitted agent functions over all lanes (one grid point's agent is enough: the
    static parts are shared, the numbers live in the states)."""

    def __init__(self, agent):
        self.act = jax.jit(jax.vmap(lambda s, o, u: agent.act(s, o, u)))
        self.greedy = jax.jit(jax.vmap(lambda s, o, u: agent.act(s, o, u, explore=False)))
        self.learn = jax.jit(jax.vmap(agent.learn))


def train_host(config, env, points, agents, kind, on_chunk: Callable | None = None) -> TrainResult:
    """Train a tabular agent (`kind`: its `AgentKind`) on a host env: `config.episodes` episodes
    per lane, `config.chunk_steps` per chunk (deep agents:
    `qlearn.training.host_deep_loop.train_host_deep`)."""
    n_lanes = len(points) * config.seeds
    envs = lane_envs(env, n_lanes)
    states = initial_agent_states(config, env, agents, kind)
    batch = HostLanes(agents[0])
    rng = np.random.default_rng(config.seed)
    episodes = config.episodes
    metrics = np.zeros((n_lanes, episodes, len(METRIC_COLUMNS)), np.float32)
    done_count = np.zeros(n_lanes, np.int64)
    running = np.zeros((n_lanes, 3), np.float64)  # return, length, penalties of the current episode
    obs = np.array([e.reset(seed=config.seed * 1_000_003 + lane)[0] for lane, e in enumerate(envs)], np.int32)
    actions = np.asarray(batch.act(states, jnp.asarray(obs), jnp.asarray(rng.random(n_lanes), jnp.float32)))
    result = TrainResult(config=config, points=points, env=env, agents=agents, lanes=None, chunk_log=[],
                         compile_seconds=0.0, train_seconds=0.0)
    while done_count.min() < episodes:
        started = time.perf_counter()
        before = states
        with timings.phase("train"):  # its first steps compile the batched agent functions: apart
            for _ in range(config.chunk_steps):
                if done_count.min() >= episodes:
                    break
                states, obs, actions = _host_step(envs, agents[0], batch, states, obs, actions, rng, metrics,
                                                  done_count, running, episodes)
        seconds = time.perf_counter() - started
        result.train_seconds += seconds
        result.lanes = _as_lanes(states, obs, actions, running, metrics)
        result.chunk_log.append(chunk_entry(jax.vmap(kind.lane_stats)(before, states), done_count, seconds))
        if on_chunk is not None and on_chunk(result):
            break
    return result


def _host_step(envs, agent, batch, states, obs, actions, rng, metrics, done_count, running, episodes):
    """One step of every lane (the host twin of `tabular_loop.make_step`); updates the numpy arrays in place."""
    n_lanes = len(envs)
    active = done_count < episodes
    outcome = [e.step(int(a)) if live else (o, 0.0, False, False, {})
               for e, a, o, live in zip(envs, actions, obs, active)]
    final_obs = np.array([o for o, *_ in outcome], np.int32)
    reward = np.array([r for _, r, *_ in outcome], np.float32)
    terminated = np.array([t for _, _, t, _, _ in outcome], bool)
    truncated = np.array([t for *_, t, _ in outcome], bool)
    done = (terminated | truncated) & active
    next_obs = final_obs.copy()
    for lane in np.flatnonzero(done):
        next_obs[lane] = envs[lane].reset()[0]
    u = jnp.asarray(rng.random((2, n_lanes)), jnp.float32)
    transition = Transition(obs=jnp.asarray(obs), action=jnp.asarray(actions), reward=jnp.asarray(reward),
                            next_obs=jnp.asarray(final_obs), terminated=jnp.asarray(terminated),
                            truncated=jnp.asarray(truncated), next_action=jnp.full(n_lanes, -1, jnp.int32),
                            mask=jnp.asarray(active, jnp.float32))
    if agent.needs_next_action:
        final_action = batch.act(states, jnp.asarray(final_obs), u[0])
        states = batch.learn(states, transition.replace(next_action=final_action), u[1])
        reset_action = batch.act(states, jnp.asarray(next_obs), u[1])
        next_action = np.where(done, np.asarray(reset_action), np.asarray(final_action))
    else:
        states = batch.learn(states, transition, u[1])
        next_action = np.asarray(batch.act(states, jnp.asarray(next_obs), u[0]))
    _record(metrics, done_count, running, reward, terminated, truncated, outcome, active, done)
    return states, next_obs, next_action


def _record(metrics, done_count, running, reward, terminated, truncated, outcome, active, done):
    """Write each active lane's running episode row; start a new row where an episode ended."""
    penalty = np.array([bool(info.get("penalty", False)) for *_, info in outcome])
    success = np.array([episode_success(info, r, t) for (*_, info), r, t in zip(outcome, reward, terminated)])
    running[active] += np.stack([reward, np.ones_like(reward), penalty], axis=1)[active]
    for lane in np.flatnonzero(active):
        metrics[lane, done_count[lane]] = (running[lane, 0], running[lane, 1], terminated[lane], truncated[lane],
                                           running[lane, 2], success[lane])
    running[done] = 0.0
    done_count[done] += 1


def _as_lanes(states, obs, actions, running, metrics) -> Lane:
    return Lane(agent=states, env_state=None, obs=jnp.asarray(obs), action=jnp.asarray(actions),
                episode_totals=jnp.asarray(running, jnp.float32),
                metrics=jnp.asarray(metrics),
                key_data=jnp.zeros((len(obs), 2), jnp.uint32))
