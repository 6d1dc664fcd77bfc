"""Gymnasium envs on the host: one copy per lane, vector envs, their observations and info flags, and
greedy rollouts of every lane (what the host loops and the evaluation of a host env share)."""

from __future__ import annotations

import copy
from typing import Callable

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from qlearn.errors import QlearnError


def lane_envs(env, n_lanes: int) -> list[gymnasium.Env]:
    """One Gymnasium env per lane: the host env's own, then copies of its `base` (fresh
    `gymnasium.make` copies of a registered id, else deep copies), each in the env's qlearn layers."""
    return [env.env] + [env.wrap(copy) for copy in _base_copies(env, n_lanes - 1)]


def _base_copies(env, n: int) -> list[gymnasium.Env]:
    base = env.base
    registered = base.spec
    if registered is not None and registered.id in gymnasium.registry:
        try:
            # From the env's own spec, not its id: the spec holds the options it was made with,
            # the time limit among them (by id, `max_episode_steps=30` gave copies Gymnasium's 999).
            return [gymnasium.make(registered) for _ in range(n)]
        except Exception:  # an env made with options gymnasium.make cannot repeat
            pass
    try:
        return [copy.deepcopy(base) for _ in range(n)]
    except Exception as error:
        raise QlearnError(f"Cannot make {n + 1} copies of {env.spec.id} for {n + 1} lanes ({error}); "
                          "train one seed, or register the env with gymnasium.register.") from None


def episode_success(info: dict, reward: float, terminated: bool) -> bool:
    """Whether a host env's episode ended in success: `info["success"]` or `info["is_success"]`
    when the env says so, else termination on a positive reward (FrozenLake's goal, not a hole)."""
    for key in ("success", "is_success"):
        if key in info:
            return bool(info[key]) and bool(terminated)
    return bool(terminated) and reward > 0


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
    if obs.dtype == np.uint8 and obs.ndim >= 4:  # a batch of screens: uint8 all the way to the replay
        return obs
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


def _info_column(infos: dict, key: str, done: np.ndarray, dtype=bool) -> tuple[np.ndarray, np.ndarray]:
    """([N] `dtype` value, [N] bool present) of an info key of this step: from `final_info` where
    the episode ended (the vector info holds the reset's info there), else from the info."""
    n = len(done)
    value, present = np.zeros(n, dtype), np.zeros(n, bool)
    for source, rows in ((infos, ~done), (infos.get("final_info", {}), done)):
        if key in source:
            mask = source.get("_" + key, np.ones(n, bool)) & rows
            value[mask] = np.asarray(source[key])[mask].astype(dtype)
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


def learning_signals(infos: dict, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray):
    """([N] float32 reward, [N] bool terminated) of one vector step as the agent learns from them:
    an env's `info["learning_reward"]` (Atari's clipped reward) where it gives one, and terminal
    also where `info["life_lost"]` (`qlearn.envs.atari`); else the step's own."""
    done = terminated | truncated
    clipped, present = _info_column(infos, "learning_reward", done, np.float32)
    life_lost, _ = _info_column(infos, "life_lost", done)
    return np.where(present, clipped, reward).astype(np.float32), terminated | life_lost


def act_uniforms(rng: np.random.Generator, agent, n_lanes: int, n_envs: int) -> np.ndarray:
    """[L, N] float32 uniforms for a batched act (a DQN's one per env), or [L, N, *act_noise_shape]
    (an actor-critic's one per action dimension)."""
    return rng.random((n_lanes, n_envs, *(getattr(agent, "act_noise_shape", None) or ())), np.float32)


def flat_actions(actions) -> np.ndarray:
    """[L * N, ...] the vector env's actions from a batched act's [L, N, ...] (int32 indices, or a
    Box's float32 actions [L, N, A])."""
    actions = np.asarray(actions)
    return actions.reshape(actions.shape[0] * actions.shape[1], *actions.shape[2:])


def action_dtype(agent):
    """The dtype of the actions `agent.act` returns: float32 for continuous actions, else int32."""
    return np.float32 if getattr(agent, "act_noise_shape", None) is not None else np.int32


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
            rows = _one_episode_each(vec, agent, act, agent_states, seeds, limit, rng)
            keep = index < episodes
            for name in names:
                out[name][:, index[keep]] = rows[name][:, keep]
    finally:
        vec.close()
    return out


def _one_episode_each(vec, agent, act, agent_states, seeds: np.ndarray, limit: int, rng) -> dict[str, np.ndarray]:
    """Play one episode in every sub-env ([L, N] of them, seeded by `seeds` [L, N]): [L, N] totals;
    an episode not over after `limit` steps counts as truncated."""
    shape = seeds.shape
    obs = obs_array(vec.reset(seed=[int(s) for s in seeds.ravel()])[0])
    totals = {name: np.zeros(shape[0] * shape[1]) for name in ("return", "length", "penalties")}
    flags = {name: np.zeros(shape[0] * shape[1], bool) for name in ("terminated", "truncated", "success")}
    over = np.zeros(shape[0] * shape[1], bool)
    for _ in range(limit):
        u = jnp.asarray(act_uniforms(rng, agent, *shape))
        actions = flat_actions(act(agent_states, jnp.asarray(obs.reshape(*shape, *obs.shape[1:])), u))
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
