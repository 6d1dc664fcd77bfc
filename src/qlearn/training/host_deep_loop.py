"""The host-side loop for deep agents: DQN and the Q-network on any Gymnasium env with discrete actions,
TD3 and SAC on any with Box actions.

All lanes' envs (L lanes x E = `agent.num_envs` envs each) are sub-envs of one Gymnasium
`SyncVectorEnv` that resets an ending episode in the same step, so a step hands back the reset
obs for acting and `info["final_obs"]` for the transition. Acting, observing and learning are the
agent's pure functions, jitted and vmapped over lanes, in the order of
`qlearn.training.deep_loop.make_iteration`: `train_frequency` env steps (act, step, observe), then one
learn round (target update, `gradient_steps` gradient steps). To cut dispatches, each env step
is one compiled call (`make_host_step`): observe the step's transitions (and learn, after an
iteration's last step), then act on the next obs, which is the same order.

Where a step's time goes (cProfile, LunarLander-v3, one env, random actions, learning off, 2 loaded
cores): before the step took one array per Transition field, about 0.5 ms per env step, of which
the compiled call was 0.28 ms (0.09 of it dispatching the agent state's 64 leaves, 0.05 acting,
0.09 storing the transition, 0.05 the skipped learn round's `lax.cond`), Gymnasium's vector step
0.05-0.14 ms (Box2D itself 0.04) and the host's bookkeeping the rest. Now a step moves two arrays
(`make_host_step`), keeps what it acted on on the device, and skips bookkeeping that finds nothing
to do; one compiled call serves all lanes x envs, so with more envs per lane the fixed cost of a
call is shared (`benchmarks/host_loop.py` prints the loop against the raw vector env).

Sub-env `l * E + e` is env `e` of lane `l`; the result's arrays have the native deep lane's form
(`obs` [L, E, ...], `action` [L, E], `episode_totals` [L, E, 3]).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

import qlearn.timings as timings
from qlearn.agents.base import Transition
from qlearn.errors import QlearnError
from qlearn.training.chunks import chunk_entry
from qlearn.training.config import METRIC_COLUMNS
from qlearn.training.deep_loop import NO_STEP_LIMIT, learn_round
from qlearn.training.host_envs import (act_uniforms, action_dtype, batched_act, final_obs, flat_actions, host_rollouts,
                                       lane_envs, learning_signals, obs_array, step_flags, vector_env)
from qlearn.training.lanes import Lane, initial_agent_states
from qlearn.training.result import TrainResult


def make_host_step(agent) -> Callable:
    """`step(states, obs, actions, obs_pair, numbers, learn_now) -> (states, next_obs, next_actions)`,
    jitted: every lane observes its [E] transitions, then (when `learn_now`, after an iteration's
    last env step) runs its learn round, then acts on the next obs with the step's uniforms.

    `obs` [L, E, ...] and `actions` [L, E, ...] are the last call's outputs, already on the device
    (what was acted on and how); what the env step brought comes in two host arrays, so a step
    moves its observations to the device once for all envs: `obs_pair` [L, E, 2, ...] (the final
    obs each action led to, then the next obs acted on: the reset obs where an episode ended) and
    `numbers` [L, E, 5 + U] float32 (`step_numbers`: reward, terminated, truncated, the transition's
    mask, the lane's learning flag, then U act uniforms). Each array a jitted call takes costs a
    transfer and its share of the dispatch: the eight arrays of a host-built `Transition`, the
    obs and the uniforms cost 0.55 ms a step where these two cost (LunarLander, one env, `benchmarks/host_loop.py`).

    One compiled function for both kinds of step: `learn_now` is one unbatched flag, so `lax.cond`
    really skips the learn round (a per-lane flag under vmap would run it at every step), and the
    program compiles once instead of twice (seconds each on a busy CPU). The states are donated:
    each step rewrites one row of the replay buffer, and without donation every call copied the
    whole buffer (2.4 ms a step instead of 0.9 on CartPole). So the loop never reads a state it
    has passed on; the result gets copies (`as_lanes`).
    """
    act_envs = jax.vmap(agent.act, in_axes=(None, 0, 0))
    observe = jax.vmap(agent.observe)
    learn = jax.vmap(lambda state, active: learn_round(agent, state, active))
    noise_shape = getattr(agent, "act_noise_shape", None) or ()
    dtype = action_dtype(agent)

    def step(states, obs, actions, obs_pair, numbers, learn_now):
        final, next_obs = obs_pair[:, :, 0], obs_pair[:, :, 1]
        reward, terminated, truncated, mask, learning = (numbers[..., i] for i in range(5))
        u = numbers[..., 5:].reshape(*numbers.shape[:2], *noise_shape)
        transitions = Transition(obs=obs, action=actions.astype(dtype), reward=reward, next_obs=final,
                                 terminated=terminated > 0, truncated=truncated > 0,
                                 next_action=jnp.full(reward.shape, -1, jnp.int32), mask=mask)
        states = observe(states, transitions)
        learning = learning[:, 0] > 0
        if isinstance(learn_now, bool):  # one program of the two (stacked frames, below)
            states = learn(states, learning) if learn_now else states
        else:
            states = jax.lax.cond(learn_now, learn, lambda s, _: s, states, learning)
        return states, next_obs, jax.vmap(act_envs)(states, next_obs, u)

    if not getattr(agent, "stacks_frames", False):
        return jax.jit(step, donate_argnums=0)
    # Stacked frames: XLA's CPU backend ran the Nature CNN's gradient step 7x slower inside a
    # `lax.cond` branch (720 ms against 100), so the steps that learn and those that do not are
    # two programs, chosen on the host.
    programs = {flag: jax.jit(functools.partial(step, learn_now=flag), donate_argnums=0) for flag in (False, True)}
    return lambda states, obs, actions, obs_pair, numbers, learn_now: programs[bool(learn_now)](
        states, obs, actions, obs_pair, numbers)


def step_numbers(reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, mask: np.ndarray,
                 learning: np.ndarray, u: np.ndarray) -> np.ndarray:
    """[L, E, 5 + U] float32: a step's reward, terminated, truncated, mask (each [L, E]), the lanes'
    learning flags ([L], repeated over E) and the act uniforms u ([L, E] or [L, E, *act_noise_shape])
    side by side, for `make_host_step`'s one float transfer (exact: flags are 0 or 1)."""
    n_lanes, n_envs = u.shape[:2]
    out = np.empty((n_lanes, n_envs, 5 + int(np.prod(u.shape[2:], dtype=int))), np.float32)
    out[..., 0], out[..., 1], out[..., 2], out[..., 3] = reward, terminated, truncated, mask
    out[..., 4] = learning[:, None]
    out[..., 5:] = u.reshape(n_lanes, n_envs, -1)
    return out


@dataclasses.dataclass
class HostRun:
    """The mutable state of a host run between steps (numpy on the host, agent states on device).

    Attributes:
        states: agent states [L]; obs: [L * E, ...] current observations; actions: [L * E] chosen for them.
        device_obs, device_actions: the same [L, E, ...] on the device (the next step's transitions
            read them there: they are not moved again).
        running: [L * E, 3] return, length, penalties of each sub-env's current episode.
        metrics: [L, episodes, 6] rows of METRIC_COLUMNS; episodes_done: [L] episodes finished
            while active (the agent's own episode counter, mirrored so the host needs no sync);
        steps_done: [L] env steps taken while active (mirrors the agent's step counter).
    """

    vec: Any
    states: Any
    obs: np.ndarray
    actions: np.ndarray
    device_obs: Any
    device_actions: Any
    running: np.ndarray
    metrics: np.ndarray
    episodes_done: np.ndarray
    steps_done: np.ndarray
    rng: np.random.Generator


def lane_active(run: HostRun, episodes: int, steps: int | None) -> np.ndarray:
    """[L] bool: the lane still has budget (as `deep_loop.is_active`)."""
    limit = NO_STEP_LIMIT if steps is None else steps
    return (run.episodes_done < episodes) & (run.steps_done < limit)


def env_step(run: HostRun, active: np.ndarray, n_envs: int) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Step every sub-env with its action and file finished episodes: the step's `obs_pair`
    [L, E, 2, ...] (final obs, next obs) and its (reward, terminated, truncated, mask) [L, E] for
    `make_host_step`; the mask is the lane's activity. Sets `run.obs` to the next obs (the reset
    obs where an episode ended)."""
    n_lanes = len(active)
    next_obs, reward, terminated, truncated, infos = run.vec.step(run.actions)
    next_obs = obs_array(next_obs)
    reward = np.asarray(reward, np.float32)
    terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
    penalty, success = step_flags(infos, reward, terminated, truncated)
    live = np.repeat(active, n_envs)
    record(run, reward, terminated, truncated, penalty, success, live, n_envs)
    # The episode's metrics take the env's own; the agent learns from clipped rewards, lost lives (Atari).
    learned_reward, learned_terminal = learning_signals(infos, reward, terminated, truncated)
    lanes = lambda x: x.reshape(n_lanes, n_envs, *x.shape[1:])  # noqa: E731
    obs_pair = lanes(np.stack((final_obs(next_obs, infos, terminated | truncated), next_obs), axis=1))
    run.obs = next_obs
    return obs_pair, (lanes(learned_reward), lanes(learned_terminal), lanes(truncated), lanes(live))


def record(run: HostRun, reward, terminated, truncated, penalty, success, live, n_envs: int) -> None:
    """Add the step to the running totals of live sub-envs; file each finished episode of an active
    lane as its next metrics row (rows past the episode budget are dropped, as `record_block` does)."""
    step = np.stack([reward, np.ones_like(reward), penalty], axis=1)
    if live.all():  # the usual case: no fancy indexing
        run.running += step
    else:
        run.running[live] += step[live]
    run.steps_done += live.reshape(-1, n_envs).sum(axis=1)
    done = terminated | truncated
    if not done.any():
        return
    for i in np.flatnonzero(done & live):
        lane = i // n_envs
        row = run.episodes_done[lane]
        if row < run.metrics.shape[1]:
            total, length, penalties = run.running[i]
            run.metrics[lane, row] = (total, length, terminated[i], truncated[i], penalties, success[i])
        run.episodes_done[lane] += 1
    run.running[done] = 0.0


def iteration(run: HostRun, host_step: Callable, agent, episodes: int, steps: int | None) -> None:
    """One deep iteration of every lane: `train_frequency` env steps, then the learn round."""
    n_lanes, n_envs = len(run.episodes_done), agent.num_envs
    learning = lane_active(run, episodes, steps)  # learns after the steps it was active for
    frequency = agent.config.train_frequency
    for step in range(frequency):
        active = lane_active(run, episodes, steps)
        obs_pair, flags = env_step(run, active, n_envs)
        numbers = step_numbers(*flags, learning, act_uniforms(run.rng, agent, n_lanes, n_envs))
        learn_now = step == frequency - 1 and learns_now(agent, learning, run.steps_done)
        run.states, run.device_obs, run.device_actions = host_step(run.states, run.device_obs, run.device_actions,
                                                                   obs_pair, numbers, learn_now)
        run.actions = flat_actions(run.device_actions)


def learns_now(agent, learning: np.ndarray, steps_done: np.ndarray) -> bool:
    """Whether an iteration's learn round runs: only once a learning lane has taken
    `learning_starts` env steps (`steps_done` [L] mirrors the agents' step counters). Before that
    no lane is `ready`: the round's gradient steps are masked out and its target update is not due
    (no gradient step yet), so skipping it changes no parameter. A DQN's masked steps still split
    the state's key, so a host run with `learning_starts` > 0 now draws other (equally random)
    batches than before this skip; native runs, and host runs learning from step 0, are unchanged.
    Measured: the masked round made an idle step 2.8x as long (LunarLander, one env)."""
    starts = getattr(getattr(agent, "config", None), "learning_starts", 0) or 0
    return bool(np.any(learning & (steps_done >= starts)))


# Sub-envs of one host run at most (lanes x num_envs): each is a Gymnasium env object stepped in
# this process, and a typo (--num-envs 100000) would build them all before the first step.
MAX_HOST_ENVS = 4096


def check_host_envs(n_envs: int, n_lanes: int) -> None:
    """Refuse more than MAX_HOST_ENVS sub-envs in one sentence."""
    total = n_envs * n_lanes
    if total > MAX_HOST_ENVS:
        raise QlearnError(f"num_envs {n_envs} x {n_lanes} lane{'s' if n_lanes != 1 else ''} is {total:,} Gymnasium "
                          f"envs stepped in this process, over the {MAX_HOST_ENVS:,} allowed; use a smaller "
                          "--num-envs or fewer --seeds.")


def start(config, env, agents, n_lanes: int, kind) -> tuple[HostRun, Callable]:
    """The vector env of L * E sub-envs, reset with seeds `config.seed * 1_000_003 + index`, and
    the first actions (a first step that only acts: its transitions have mask 0)."""
    agent = agents[0]
    n_envs = agent.num_envs
    check_host_envs(n_envs, n_lanes)
    vec = vector_env(lane_envs(env, n_lanes * n_envs))
    obs = obs_array(vec.reset(seed=config.seed * 1_000_003)[0])  # sub-env i gets seed + i
    host_step = make_host_step(agent)
    rng = np.random.default_rng(config.seed)
    states = initial_agent_states(config, env, agents, kind)
    obs_lanes = obs.reshape(n_lanes, n_envs, *obs.shape[1:])
    noise_shape = getattr(agent, "act_noise_shape", None) or ()
    idle_actions = jnp.zeros((n_lanes, n_envs, *noise_shape), action_dtype(agent))
    zeros, off = np.zeros((n_lanes, n_envs)), np.zeros(n_lanes, bool)
    numbers = step_numbers(zeros, zeros, zeros, zeros, off, act_uniforms(rng, agent, n_lanes, n_envs))
    states, device_obs, device_actions = host_step(states, jnp.asarray(obs_lanes), idle_actions,
                                                   np.stack((obs_lanes, obs_lanes), axis=2), numbers, False)
    run = HostRun(vec=vec, states=states, obs=obs, actions=flat_actions(device_actions), device_obs=device_obs,
                  device_actions=device_actions, running=np.zeros((n_lanes * n_envs, 3)),
                  metrics=np.zeros((n_lanes, config.episodes, len(METRIC_COLUMNS)), np.float32),
                  episodes_done=np.zeros(n_lanes, np.int64), steps_done=np.zeros(n_lanes, np.int64), rng=rng)
    return run, host_step


def as_lanes(run: HostRun, n_envs: int) -> Lane:
    """The run as batched `Lane`s [L] (no env state: the envs live in Gymnasium)."""
    n_lanes = len(run.episodes_done)
    per_lane = lambda x: x.reshape(n_lanes, n_envs, *x.shape[1:])  # noqa: E731
    # A copy: the loop donates its states to the next step.
    return Lane(agent=jax.tree.map(jnp.copy, run.states), env_state=None, obs=jnp.asarray(per_lane(run.obs)),
                action=jnp.asarray(per_lane(run.actions)),
                episode_totals=jnp.asarray(per_lane(run.running), jnp.float32), metrics=jnp.asarray(run.metrics),
                key_data=jnp.zeros((n_lanes, 2), jnp.uint32))


def host_greedy_returns(config, env, agent) -> Callable:
    """`returns(states [L], key) -> ([L, solve_episodes] greedy returns, next key)` on fresh seeds
    at each call, drawn from `key` (the host twin of `greedy_evaluations.native_returns`); the
    batched act is compiled once."""
    act = batched_act(agent, explore=False)

    def returns(states, key):
        key, now = jax.random.split(key)
        seed = int(jax.random.randint(now, (), 0, 2**31 - 1))  # Gymnasium's envs take integer seeds
        return host_rollouts(env, agent, states, config.solve_episodes, seed, act=act)["return"], key

    return returns


def train_host_deep(config, env, points, agents, kind, on_chunk: Callable | None = None) -> TrainResult:
    """Train a deep agent (`kind`: its `AgentKind`) on a host env until every lane has used its
    budget (`config.episodes`, `config.steps`), in chunks of `kind.chunk_length(config)` env steps
    per lane, each followed by a greedy evaluation (best parameters, solved early stop) and
    `on_chunk(result)`."""
    began = time.perf_counter()
    agent = agents[0]
    n_lanes = len(points) * config.seeds
    run, host_step = start(config, env, agents, n_lanes, kind)
    per_chunk = max(1, kind.chunk_length(config) // (agent.config.train_frequency * agent.num_envs))
    summarise = kind.summariser(config, env.spec, lambda: host_greedy_returns(config, env, agent))
    result = TrainResult(config=config, points=points, env=env, agents=agents, lanes=as_lanes(run, agent.num_envs),
                         chunk_log=[], compile_seconds=0.0, train_seconds=0.0, began=began)
    try:
        while lane_active(run, config.episodes, config.steps).any():
            started = time.perf_counter()
            with timings.phase("train"):  # its first steps compile the agent's functions: apart
                for _ in range(per_chunk):
                    if not lane_active(run, config.episodes, config.steps).any():
                        break
                    iteration(run, host_step, agent, config.episodes, config.steps)
            seconds = time.perf_counter() - started
            result.train_seconds += seconds
            result.lanes = as_lanes(run, agent.num_envs)
            # A deep lane's chunk stats read only the state after the chunk (the one before was donated).
            stats = jax.vmap(kind.lane_stats)(result.lanes.agent, result.lanes.agent)
            result.chunk_log.append(chunk_entry(stats, run.episodes_done, seconds))
            result.stopped_early = summarise(result)
            if (on_chunk is not None and on_chunk(result)) or result.stopped_early:
                break
    finally:
        for copy in run.vec.envs[1:]:  # the first sub-env is the caller's own env: left open
            copy.close()
    return result
