"""The host-side loop: the same compiled agent functions on any discrete Gymnasium env.

Environments that have no native JAX version are stepped in Python, one `gymnasium.Env` per
lane; acting and learning run as jitted, vmapped agent functions over all lanes at once. The
result has the same form as the compiled loop's (`TrainResult` with `Lane` arrays), so runs,
evaluation and the CLI treat both paths alike. It is slower, not different: the order of act,
step and learn is the one in `qlearn.training.make_step`.
"""

from __future__ import annotations

import copy
import time
from typing import Any, Callable

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from qlearn.agents import Transition
from qlearn.errors import QlearnError
from qlearn.training import METRIC_COLUMNS, Lane, TrainResult, initial_agent_states


def lane_envs(env, n_lanes: int) -> list[gymnasium.Env]:
    """One Gymnasium env per lane: fresh `gymnasium.make` copies of a registered id, else deep copies."""
    base = env.env
    registered = base.spec
    if registered is not None and registered.id in gymnasium.registry:
        try:
            return [base] + [gymnasium.make(registered.id, **registered.kwargs) for _ in range(n_lanes - 1)]
        except Exception:  # an env made with options gymnasium.make cannot repeat
            pass
    try:
        return [base] + [copy.deepcopy(base) for _ in range(n_lanes - 1)]
    except Exception as error:
        raise QlearnError(f"Cannot make {n_lanes} copies of {env.spec.id} for {n_lanes} lanes ({error}); "
                          "train one seed, or register the env with gymnasium.register.") from None


class HostLanes:
    """Batched, jitted agent functions over all lanes (one grid point's agent is enough: the
    static parts are shared, the numbers live in the states)."""

    def __init__(self, agent):
        self.act = jax.jit(jax.vmap(lambda s, o, u: agent.act(s, o, u)))
        self.greedy = jax.jit(jax.vmap(lambda s, o, u: agent.act(s, o, u, explore=False)))
        self.learn = jax.jit(jax.vmap(agent.learn))


def train_host(config, env, points, agents, on_chunk: Callable | None = None) -> TrainResult:
    """Train on a host env: `config.episodes` episodes per lane, `config.chunk_steps` per chunk
    (deep agents: `qlearn.host_deep.train_host_deep`)."""
    if config.is_deep:
        from qlearn.host_deep import train_host_deep

        return train_host_deep(config, env, points, agents, on_chunk=on_chunk)
    n_lanes = len(points) * config.seeds
    envs = lane_envs(env, n_lanes)
    states = initial_agent_states(config, env, agents)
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
        for _ in range(config.chunk_steps):
            if done_count.min() >= episodes:
                break
            states, obs, actions = _host_step(envs, agents[0], batch, states, obs, actions, rng, metrics,
                                              done_count, running, episodes)
        seconds = time.perf_counter() - started
        result.train_seconds += seconds
        result.lanes = _as_lanes(states, obs, actions, running, metrics)
        result.chunk_log.append(_chunk_entry(before, states, done_count, seconds))
        if on_chunk is not None and on_chunk(result):
            break
    return result


def _host_step(envs, agent, batch, states, obs, actions, rng, metrics, done_count, running, episodes):
    """One step of every lane (the host twin of `training.make_step`); updates the numpy arrays in place."""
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


def episode_success(info: dict, reward: float, terminated: bool) -> bool:
    """Whether a host env's episode ended in success: `info["success"]` or `info["is_success"]`
    when the env says so, else termination on a positive reward (FrozenLake's goal, not a hole)."""
    for key in ("success", "is_success"):
        if key in info:
            return bool(info[key]) and bool(terminated)
    return bool(terminated) and reward > 0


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


def _chunk_entry(before, after, done_count, seconds) -> dict[str, Any]:
    from qlearn.training import _chunk_entry as entry, lane_stats

    stats = jax.vmap(lane_stats)(before, after)
    return entry(stats, done_count, seconds)


# Sub-envs of one evaluation vector env at most: evaluating 1000 episodes of many lanes runs in
# rounds rather than building thousands of env copies at once.
MAX_EVAL_ENVS = 256


def vector_env(envs: list[gymnasium.Env]) -> gymnasium.vector.SyncVectorEnv:
    """A vector env over these sub-envs that resets an ending one in the same step, so the step
    returns the next episode's first obs and `info["final_obs"]` the final one (which a
    transition needs as next_obs)."""
    return gymnasium.vector.SyncVectorEnv([lambda e=e: e for e in envs], copy=False,
                                          autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP)


def obs_array(obs) -> np.ndarray:
    """A batch of Gymnasium observations as the agents take them: int32 for integer (Discrete)
    observations, float32 otherwise (Box is float64 or float32); a Tuple space's batch (a tuple
    of [N] arrays) side by side as [N, k]."""
    if isinstance(obs, tuple):
        obs = np.stack([np.asarray(part) for part in obs], axis=-1)
    obs = np.asarray(obs)
    return obs.astype(np.int32 if np.issubdtype(obs.dtype, np.integer) or obs.dtype == bool else np.float32)


def final_obs(obs: np.ndarray, infos: dict, done: np.ndarray) -> np.ndarray:
    """[N, ...] the obs each step led to: `info["final_obs"]` where an episode ended (the vector
    env already put the reset obs in `obs` there), else `obs`."""
    out = obs.copy()
    for i in np.flatnonzero(done):
        single = infos["final_obs"][i]
        as_batch = tuple(np.asarray([part]) for part in single) if isinstance(single, tuple) else np.asarray(single)[None]
        out[i] = obs_array(as_batch)[0]
    return out


def _info_column(infos: dict, key: str, done: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([N] bool value, [N] bool present) of an info key of this step: from `final_info` where
    the episode ended (the vector info holds the reset's info there), else from the info."""
    n = len(done)
    value, present = np.zeros(n, bool), np.zeros(n, bool)
    for source, rows in ((infos, ~done), (infos.get("final_info", {}), done)):
        if key in source:
            mask = source.get("_" + key, np.ones(n, bool)) & rows
            value[mask] = np.asarray(source[key])[mask].astype(bool)
            present |= mask
    return value, present


def step_flags(infos: dict, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray):
    """([N] penalty, [N] success) of one vector step, as `episode_success` reads a single env's."""
    done = terminated | truncated
    penalty, _ = _info_column(infos, "penalty", done)
    success = terminated & (reward > 0)
    for key in ("is_success", "success"):  # "success" wins when both are given, as in episode_success
        value, present = _info_column(infos, key, done)
        success = np.where(present, value & terminated, success)
    return penalty, success


def batched_act(agent, explore: bool) -> Callable:
    """`act(states [L], obs [L, N, ...], u [L, N]) -> [L, N]` actions, jitted: every lane's agent
    on N observations at once."""
    one_lane = jax.vmap(lambda s, o, u: agent.act(s, o, u, explore=explore), in_axes=(None, 0, 0))
    return jax.jit(jax.vmap(one_lane))


def host_rollouts(env, agent, agent_states, episodes: int, seed: int, explore: bool = False,
                  max_steps: int = 1000, act: Callable | None = None) -> dict[str, np.ndarray]:
    """Greedy episodes on a host env for every lane: [L, episodes] arrays, as `evaluation.rollouts_per_lane`.

    The episodes run side by side in one vector env (in rounds of up to MAX_EVAL_ENVS sub-envs),
    one batched act per step; each sub-env plays exactly one episode per round (what comes after
    its first end is ignored). Episode k of lane l starts from `reset(seed=seed * 1_000_003 +
    l * episodes + k)`. `act`: a `batched_act` to reuse (it is compiled once per function).
    """
    n_lanes = jax.tree.leaves(agent_states)[0].shape[0]
    per_round = max(1, min(episodes, MAX_EVAL_ENVS // n_lanes))
    act = act or batched_act(agent, explore)
    vec = vector_env(lane_envs(env, n_lanes * per_round + 1)[1:])  # copies: the base env may be training
    rng = np.random.default_rng(seed)
    limit = env.spec.max_steps or max_steps
    names = ("return", "length", "terminated", "truncated", "success", "penalties")
    out = {name: np.zeros((n_lanes, episodes)) for name in names}
    try:
        for first in range(0, episodes, per_round):
            index = first + np.arange(per_round)
            seeds = (seed * 1_000_003 + np.arange(n_lanes)[:, None] * episodes + index[None, :]) % 2**32
            rows = _one_episode_each(vec, act, agent_states, seeds, limit, rng)
            keep = index < episodes
            for name in names:
                out[name][:, index[keep]] = rows[name][:, keep]
    finally:
        vec.close()
    return out


def _one_episode_each(vec, act, agent_states, seeds: np.ndarray, limit: int, rng) -> dict[str, np.ndarray]:
    """Play one episode in every sub-env ([L, N] of them, seeded by `seeds` [L, N]): [L, N] totals;
    an episode not over after `limit` steps counts as truncated."""
    shape = seeds.shape
    obs = obs_array(vec.reset(seed=[int(s) for s in seeds.ravel()])[0])
    totals = {name: np.zeros(shape[0] * shape[1]) for name in ("return", "length", "penalties")}
    flags = {name: np.zeros(shape[0] * shape[1], bool) for name in ("terminated", "truncated", "success")}
    over = np.zeros(shape[0] * shape[1], bool)
    for _ in range(limit):
        u = jnp.asarray(rng.random(shape), jnp.float32)
        actions = np.asarray(act(agent_states, jnp.asarray(obs.reshape(*shape, *obs.shape[1:])), u)).ravel()
        next_obs, reward, terminated, truncated, infos = vec.step(actions)
        penalty, success = step_flags(infos, reward, terminated, truncated)
        live = ~over
        totals["return"] += np.where(live, reward, 0.0)
        totals["length"] += live
        totals["penalties"] += live & penalty
        for name, value in (("terminated", terminated), ("truncated", truncated), ("success", success)):
            flags[name] |= live & value
        over |= terminated | truncated
        if over.all():
            break
        obs = obs_array(next_obs)
    flags["truncated"] |= ~over  # cut at the step limit
    return {name: value.reshape(shape) for name, value in {**totals, **flags}.items()}
