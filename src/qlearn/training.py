"""The compiled training loop: many seeds and a hyperparameter grid as one `lax.scan` program.

Every training lane (one grid point x one seed) runs the same pure step, vmapped:

    act -> env.step (auto-resets) -> learn -> write this episode's row of metrics

A lane trains for exactly `episodes` episodes and then idles (its transitions get mask 0) until
the slowest lane is done, so every seed sees the same number of episodes, as in the book's loop.
Steps run in blocks of `BLOCK_STEPS`: each block draws all its uniforms at once, and a chunk of
blocks is one call of the compiled program. Between chunks the host shows progress, checkpoints and
checks the early-stop target; the chunk's input is the whole training state, so a resumed run
continues to the same numbers.

On a CPU with several cores the lanes are split across XLA host devices (one per core, see
`qlearn/__init__.py`), which runs them in parallel.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn import deep_step
from qlearn.agents import ALGOS, DEEP_ALGOS, Transition, make_agent
from qlearn.agents import dqn as dqn_lib
from qlearn.agents.dqn import DQNAgent, DQNConfig, q_network_config
from qlearn.errors import QlearnError
from qlearn.schedules import Schedule, exponential, linear

# Steps per block of pre-drawn uniforms. Small enough that a block's noise and episode rows for
# 128 lanes stay in cache: 256 ran 256 Taxi seeds 1.2-1.5x faster than 1024 on a 2-core CPU.
BLOCK_STEPS = 256
# Columns of the per-episode metrics array.
METRIC_COLUMNS = ("return", "length", "terminated", "truncated", "penalties", "success")
GRID_PARAMS = ("alpha", "gamma", "epsilon", "epsilon_decay", "epsilon_min", "temperature", "initial_q")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved as `run.json`).

    Numeric hyperparameters may be lists: the run then trains every combination (a grid), each on
    `seeds` seeds, in one compiled program. For a deep agent so may the numeric fields of `dqn`
    (`qlearn.agents.dqn.NUMERIC_FIELDS`: learning_rate, target_update, tau, exploration_fraction,
    n_step); a list in any other `dqn` field (`hidden=[(32,), (64, 64)]`, `dueling=[False, True]`)
    is one program per combination, and `train` returns a list of results.

    Attributes:
        env: environment id (Gymnasium's ids and older aliases).
        env_kwargs: the env's own keyword arguments (`is_slippery`, `map_name`, ...).
        wrappers: wrappers applied to the env in order, each a dict such as
            {"kind": "discretize", "bins": [6, 6, 12, 12]} or {"kind": "discrete_actions", "n": 5}
            (see `qlearn.envs.wrappers`).
        algo: "q-learning", "sarsa", "expected-sarsa", "double-q", "random", "q-network" or "dqn".
        episodes: episodes each seed trains for (deep agents: at most; `steps` may end it first).
        steps: env steps each seed trains for (all its parallel envs together); None: no step
            budget. The usual budget of a deep agent.
        seeds: number of independent seeds per grid point.
        seed: the root seed; seed i of every grid point uses the i-th split of `key(seed)`.
        alpha: learning rate in [0, 1] (a number, a list, or a `Schedule`).
        gamma: discount in [0, 1].
        epsilon: exploration rate in [0, 1] (the start value when it decays).
        epsilon_decay: factor per episode (epsilon * decay**episode, not below epsilon_min);
            None keeps epsilon constant.
        epsilon_min: the floor epsilon decays to.
        exploration: "epsilon-greedy", "boltzmann" or "greedy".
        temperature: Boltzmann temperature.
        initial_q: the value every Q-table entry starts at.
        tie_break: "random" or "first" for ties between equal Q-values.
        eval_episodes: greedy evaluation episodes per seed after training.
        target_return: stop early once every lane's mean return over its last 100 episodes
            reaches this; None trains all episodes.
        chunk_steps: env steps per lane in one compiled call (progress and checkpoint period).
        eval_every: env steps per lane between greedy evaluations during training (deep agents;
            None: after every chunk). Each evaluation plays `solve_episodes` episodes per lane,
            keeps each lane's best parameters, and stops training once every lane is solved.
        solve_episodes: greedy episodes of each evaluation during training (Gymnasium's "solved"
            is a mean return over 100 episodes).
        dqn: the deep agent's parts and sizes (`qlearn.agents.dqn.DQNConfig`); None: defaults.
        preset: the name of the preset this config started from (`qlearn.presets`), for the record.
    """

    env: str = "Taxi-v4"
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    wrappers: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    algo: str = "q-learning"
    episodes: int = 10_000
    seeds: int = 4
    seed: int = 0
    alpha: Any = 0.1
    gamma: Any = 0.9
    epsilon: Any = 0.1
    epsilon_decay: Any = None
    epsilon_min: Any = 0.0
    exploration: str = "epsilon-greedy"
    temperature: Any = 1.0
    initial_q: Any = 0.0
    tie_break: str = "random"
    eval_episodes: int = 1000
    target_return: float | None = None
    chunk_steps: int = 64 * BLOCK_STEPS
    steps: int | None = None
    eval_every: int | None = None
    solve_episodes: int = 100
    dqn: DQNConfig | None = None
    preset: str | None = None

    @property
    def is_deep(self) -> bool:
        return self.algo in DEEP_ALGOS

    def dqn_config(self) -> DQNConfig:
        """The deep agent's config: `dqn`, or the algo's default (chapter 5's Q-network, a DQN)."""
        if self.dqn is not None:
            return self.dqn
        return q_network_config() if self.algo == "q-network" else DQNConfig()

    def grid(self) -> list[dict[str, Any]]:
        """One dict of hyperparameters per grid point (a single point when nothing is a list)."""
        values = {name: getattr(self, name) for name in GRID_PARAMS}
        if self.is_deep:
            values.update({name: getattr(self.dqn_config(), name) for name in dqn_lib.NUMERIC_FIELDS})
        listed = [name for name, v in values.items() if isinstance(v, (list, tuple))]
        points = []
        for combo in itertools.product(*(values[name] for name in listed)):
            points.append({**values, **dict(zip(listed, combo))})
        return points

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (schedules as dicts)."""
        out = dataclasses.asdict(self)
        for name in GRID_PARAMS:
            if isinstance(getattr(self, name), Schedule):
                out[name] = schedule_to_dict(getattr(self, name))
        if self.dqn is not None:
            out["dqn"] = self.dqn.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        data = dict(data)
        for name in GRID_PARAMS:
            if isinstance(data.get(name), dict):
                data[name] = schedule_from_dict(data[name])
        if isinstance(data.get("dqn"), dict):
            data["dqn"] = DQNConfig.from_dict(data["dqn"])
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def schedule_to_dict(s: Schedule) -> dict[str, Any]:
    return {"kind": s.kind, "per": s.per, "start": float(s.start), "end": float(s.end), "rate": float(s.rate)}


def schedule_from_dict(d: dict[str, Any]) -> Schedule:
    return Schedule(start=jnp.float32(d["start"]), end=jnp.float32(d["end"]), rate=jnp.float32(d["rate"]),
                    kind=d["kind"], per=d["per"])


# -- validation ----------------------------------------------------------------------------------
def _numbers(value) -> list[float]:
    """The plain numbers in a hyperparameter value (a number, list, or schedule's start/end)."""
    items = value if isinstance(value, (list, tuple)) else [value]
    out = []
    for item in items:
        if isinstance(item, Schedule):
            out += [float(item.start), float(item.end)]
        elif item is not None:
            out.append(item)
    return out


def validate(config: TrainConfig) -> None:
    """Refuse impossible settings with one sentence each."""
    if config.algo not in ALGOS:
        raise QlearnError(f"Unknown algo {config.algo!r}; choose one of {', '.join(ALGOS)}.")
    for name in ("episodes", "seeds", "eval_episodes", "chunk_steps", "solve_episodes"):
        value = getattr(config, name)
        least = 0 if name == "eval_episodes" else 1
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < least:
            raise QlearnError(f"{name} must be a whole number >= {least}, got {value!r}.")
    for name in ("alpha", "gamma", "epsilon", "epsilon_min"):
        for v in _numbers(getattr(config, name)):
            if not isinstance(v, (int, float, np.floating)) or isinstance(v, bool) or not 0.0 <= v <= 1.0:
                raise QlearnError(f"{name} must be between 0 and 1, got {v!r}.")
    for v in _numbers(config.epsilon_decay):
        if not isinstance(v, (int, float, np.floating)) or not 0.0 < v <= 1.0:
            raise QlearnError(f"epsilon_decay is a factor per episode in (0, 1], got {v!r}; e.g. 0.999.")
    for v in _numbers(config.temperature):
        if not isinstance(v, (int, float, np.floating)) or v <= 0:
            raise QlearnError(f"temperature must be > 0, got {v!r}.")
    if config.exploration not in ("epsilon-greedy", "boltzmann", "greedy"):
        raise QlearnError(f"Unknown exploration {config.exploration!r}; choose epsilon-greedy, boltzmann or greedy.")
    decays = config.epsilon_decay if isinstance(config.epsilon_decay, (list, tuple)) else [config.epsilon_decay]
    if None in decays and len(set(d is None for d in decays)) > 1:
        raise QlearnError("epsilon_decay lists numbers and None together; give only decay factors, e.g. 1.0 for none.")
    if config.tie_break not in ("random", "first"):
        raise QlearnError(f"tie_break must be 'random' or 'first', got {config.tie_break!r}.")
    for name in ("steps", "eval_every"):
        value = getattr(config, name)
        if value is not None and (not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1):
            raise QlearnError(f"{name} must be a whole number >= 1 (or None), got {value!r}.")
    if config.is_deep and config.exploration != "epsilon-greedy":
        raise QlearnError(f"{config.algo} explores epsilon-greedily; got exploration {config.exploration!r}.")


def epsilon_schedule(config: TrainConfig, point: dict[str, Any]):
    """The grid point's exploration rate: a schedule as given; a per-episode decay; a deep agent's
    linear fall over `exploration_fraction` of its step budget; else a constant."""
    epsilon = point["epsilon"]
    if isinstance(epsilon, Schedule):
        return epsilon
    if point["epsilon_decay"] is not None:
        return exponential(epsilon, point["epsilon_decay"], end=point["epsilon_min"], per="episode")
    fraction = point.get("exploration_fraction", config.dqn_config().exploration_fraction) if config.is_deep else 0.0
    if config.steps is not None and fraction > 0:
        return linear(epsilon, point["epsilon_min"], max(1.0, fraction * config.steps))
    return epsilon


def agent_for(config: TrainConfig, point: dict[str, Any], spec=None, network=None, n_step_window=None):
    """The agent of one grid point (`spec`: the env's, needed by deep agents; `network`: a user's
    own Flax module or `KerasQNetwork` instead of the built-in one; `n_step_window`: a deep
    agent's, the largest n_step of a grid over it, so every point's agent makes the same program)."""
    if config.algo == "random":
        return make_agent("random")
    epsilon = epsilon_schedule(config, point)
    if config.is_deep:
        return DQNAgent(config=dqn_lib.point_config(config.dqn_config(), point), spec=spec, gamma=point["gamma"],
                        epsilon=epsilon, steps=config.steps, network=network, tie_break=config.tie_break,
                        rule=config.algo, n_step_window=n_step_window)
    return make_agent(
        config.algo, alpha=point["alpha"], gamma=point["gamma"], epsilon=epsilon,
        temperature=point["temperature"], exploration=config.exploration,
        initial_q=float(point["initial_q"]), tie_break=config.tie_break,
    )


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


def init_lane(env, agent, params, key: jax.Array, episodes: int, agent_state=None, numbers=None) -> Lane:
    """A lane at the start of training (`agent_state`: a fresh state made beforehand, else made
    here, from a deep agent's lane `numbers` when given).

    `episodes` is the number of metric rows (the episode budget). A deep agent's lane holds its
    `num_envs` envs side by side (see `qlearn.deep_step`).
    """
    key, reset_key, agent_key, act_key = jax.random.split(key, 4)
    if agent_state is None:
        agent_state = agent.init(agent_key, env.spec) if numbers is None else agent.init(agent_key, env.spec, numbers)
    if getattr(agent, "is_deep", False):
        env_state, obs, action, totals = deep_step.initial_deep_lane_parts(env, agent, params, reset_key)
    else:
        obs, env_state = env.reset(reset_key, params)
        action = agent.act(agent_state, obs, jax.random.uniform(act_key))
        totals = jnp.zeros(3, jnp.float32)
    return Lane(
        agent=agent_state, env_state=env_state, obs=obs, action=action, episode_totals=totals,
        metrics=jnp.zeros((episodes, len(METRIC_COLUMNS)), jnp.float32),
        key_data=jax.random.key_data(key),
    )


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

        totals, row = deep_step.episode_bookkeeping(lane.episode_totals, mask, reward, info["penalty"], terminated,
                                                    truncated, info["success"], active & done, done)
        lane = Lane(
            agent=agent_state, env_state=env_state, obs=next_obs, action=next_action,
            episode_totals=totals, metrics=lane.metrics, key_data=lane.key_data,
        )
        return lane, row

    return step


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


def block_steps(agent) -> int:
    """Env steps of one block: BLOCK_STEPS, or a deep agent's whole iterations closest to it."""
    if getattr(agent, "is_deep", False):
        return deep_step.iterations_per_block(agent, BLOCK_STEPS) * deep_step.steps_per_iteration(agent)
    return BLOCK_STEPS


def make_deep_block(env, agent, episodes: int, steps: int | None) -> Callable:
    """`run_block(lane, params) -> lane` for a deep agent: whole iterations of `qlearn.deep_step`."""
    iteration = deep_step.make_iteration(env, agent, episodes, steps)
    n_iterations = deep_step.iterations_per_block(agent, BLOCK_STEPS)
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


def make_chunk(env, agent, episodes: int, chunk_steps: int, steps: int | None = None) -> Callable:
    """`chunk(lanes, params, blocks) -> (lanes, stats)`: advance every lane by `blocks` blocks of
    `block_steps(agent)` steps (a traced count, so a shorter last chunk needs no new compile; by
    default `chunk_steps` worth). `steps` is a deep agent's step budget.

    `lanes` is a batched `Lane` [L]; `stats` holds per-lane `epsilon`, `alpha` and `max_abs_dq`
    (the largest change of any Q-value during the chunk, a convergence measure), or a deep
    agent's `epsilon` and `loss`.
    """
    n_blocks = max(1, -(-chunk_steps // block_steps(agent)))
    if getattr(agent, "is_deep", False):
        run_block = make_deep_block(env, agent, episodes, steps)
    else:
        run_block = make_tabular_block(env, agent, episodes)

    def run_lane(lane: Lane, params, blocks):
        start = lane.agent
        lane = jax.lax.fori_loop(0, blocks, lambda _, ln: run_block(ln, params), lane)
        return lane, lane_stats(start, lane.agent)

    batched = jax.vmap(run_lane, in_axes=(0, None, None))

    def run_lanes(lanes: Lane, params, blocks=n_blocks):
        # A batch of one runs unbatched: vmapped indexing turns each table lookup into a general
        # gather, which made a single seed 20x slower than the plain loop.
        if jax.tree.leaves(lanes)[0].shape[0] == 1:
            squeeze = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
            return jax.tree.map(lambda x: x[None], run_lane(squeeze(lanes), params, blocks))
        return batched(lanes, params, blocks)

    return run_lanes


def make_tabular_block(env, agent, episodes: int) -> Callable:
    """`run_block(lane, params) -> lane`: BLOCK_STEPS tabular steps on pre-drawn uniforms."""
    step = make_step(env, agent, episodes)
    n_noise = env.noise_size + agent.noise_size

    def run_block(lane: Lane, params) -> Lane:
        key, block_key = jax.random.split(jax.random.wrap_key_data(lane.key_data))
        # Drawn step-minor ([n_noise, BLOCK_STEPS]) and transposed: a short trailing axis makes
        # the vmapped generator several times slower on CPU.
        noise = jax.random.uniform(block_key, (n_noise, BLOCK_STEPS)).T
        resets = jax.vmap(lambda u: env.reset_env(u[:env.noise_size], params))(noise)
        episodes_before = lane.episodes_done
        lane = lane.replace(key_data=jax.random.key_data(key))
        lane, rows = jax.lax.scan(lambda ln, xs: step(ln, *xs, params), lane, (noise, resets))
        return lane.replace(metrics=record_block(lane.metrics, episodes_before, rows))

    return run_block


def lane_stats(before, after) -> dict[str, jax.Array]:
    """Per-chunk numbers of one lane: exploration and learning rates, and max |dQ|."""
    stats = {"step": after.step, "episode": after.episode}
    if hasattr(after, "params"):  # a deep agent
        stats.update(epsilon=after.epsilon(after.step, after.episode), loss=after.loss)
    elif hasattr(after, "q"):
        change = jnp.abs(after.values() - before.values()).max()
        stats.update(max_abs_dq=change, epsilon=after.epsilon(after.step, after.episode),
                     alpha=after.alpha(after.step, after.episode))
    return stats


def recent_mean_return(lanes: Lane, window: int = 100) -> jax.Array:
    """[L] mean return of each lane's last `window` finished episodes (nan before the first)."""
    def one(lane: Lane):
        index = jnp.arange(lane.metrics.shape[0])
        finished = (index < lane.episodes_done) & (index >= lane.episodes_done - window)
        total = jnp.sum(jnp.where(finished, lane.metrics[:, 0], 0.0))
        return total / jnp.sum(finished)
    return jax.vmap(one)(lanes)


def chunk_length(config: TrainConfig) -> int:
    """Env steps per lane of a full chunk: `eval_every` for a deep agent that evaluates on its
    own schedule (so every chunk ends in an evaluation), else `chunk_steps`."""
    return config.eval_every if config.is_deep and config.eval_every is not None else config.chunk_steps


def blocks_for_next_chunk(config: TrainConfig, done: np.ndarray, before: np.ndarray | None, blocks: int,
                          block: int = BLOCK_STEPS, steps_done: np.ndarray | None = None) -> int:
    """Blocks the next chunk runs: a full chunk, or, near the end, about what the slowest lane
    still needs (its remaining episodes at the last chunk's steps per episode, plus a margin;
    or its remaining steps under a step budget), so finished lanes idle for less. The numbers
    trained are the same either way: blocks are the unit of randomness, chunks only decide when
    the host looks.

    Args:
        done: [L] episodes finished after the last chunk; before: [L] before it (None at the
            start); blocks: the blocks the last chunk ran; block: env steps per block;
            steps_done: [L] env steps taken so far (used with `config.steps`).
    """
    full = max(1, -(-chunk_length(config) // block))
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


def compile_chunk(env, agent, episodes: int, chunk_steps: int, lanes: Lane, params, steps: int | None = None):
    """The compiled chunk program for these lanes, with the lanes placed where it expects them."""
    n_lanes = int(lanes.episodes_done.shape[0])
    chunk = split_lanes(make_chunk(env, agent, episodes, chunk_steps, steps), n_lanes)
    # No buffer donation: the lanes of the last finished chunk must stay readable, so Ctrl-C
    # during a chunk can still save them.
    lanes = place_lanes(lanes)
    compiled = jax.jit(chunk).lower(lanes, params, jnp.int32(1)).compile()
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


def stack(trees: list) -> Any:
    """Stack pytrees of equal structure along a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.concatenate(xs) if xs[0].ndim else jnp.stack(xs), *trees)


@dataclasses.dataclass
class TrainResult:
    """What `train` returns: the final lanes, the per-chunk log and the timings.

    Lanes are ordered grid point major: lane `p * seeds + i` is grid point `p`, seed `i`.

    Attributes:
        config: the run's config; points: the hyperparameters of each grid point.
        env: the env trained on; agents: the agent of each grid point.
        lanes: batched `Lane` [L] (agent states, metrics) after the last chunk.
        chunk_log: one dict per chunk (episodes done, epsilon, max |dQ|, seconds).
        compile_seconds: compiling the chunk program; train_seconds: running it.
        stopped_early: the target return was reached before the episode budget.
        eval_log: deep agents' greedy evaluations during training, one dict per evaluation
            (`step` [L], `seconds` since training began, `mean_return` [L]).
        best_params: deep agents: each lane's network parameters [L] at its best evaluation.
        best_return: [L] the best evaluation mean return of each lane (deep agents).
        solved_seconds: [L] seconds from the start of `train` (compile included) to the
            evaluation at which each lane was first solved; nan if never.
        solved_step: [L] env steps of the lane at that evaluation (-1 if never).
    """

    config: TrainConfig
    points: list[dict[str, Any]]
    env: Any
    agents: list[Any]
    lanes: Lane
    chunk_log: list[dict[str, Any]]
    compile_seconds: float
    train_seconds: float
    stopped_early: bool = False
    eval_log: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    best_params: Any = None
    best_return: np.ndarray | None = None
    solved_seconds: np.ndarray | None = None
    solved_step: np.ndarray | None = None

    @property
    def n_lanes(self) -> int:
        return len(self.points) * self.config.seeds

    def lane_point(self, lane: int) -> int:
        return lane // self.config.seeds

    def lane_seed(self, lane: int) -> int:
        return lane % self.config.seeds

    @property
    def agent(self):
        """The agent of the first grid point (all share the same rule and exploration)."""
        return self.agents[0]

    @property
    def agent_states(self):
        """Batched agent state [L]."""
        return self.lanes.agent

    @property
    def env_steps(self) -> int:
        """Env steps taken by all lanes together (idle steps not counted)."""
        return int(np.asarray(self.lanes.agent.step, np.int64).sum())

    @property
    def episodes_done(self) -> np.ndarray:
        return np.asarray(self.lanes.episodes_done)

    def metrics_frame(self):
        """A pandas DataFrame, one row per lane and finished episode: point, seed, episode, ..."""
        import pandas as pd

        metrics = np.asarray(self.lanes.metrics)
        frames = []
        for lane in range(self.n_lanes):
            # A lane of several envs can finish episodes past its budget in its last step; the
            # metrics hold the budget's rows only.
            n = min(int(self.episodes_done[lane]), metrics.shape[1])
            rows = metrics[lane, :n]
            frame = pd.DataFrame(rows, columns=list(METRIC_COLUMNS))
            frame.insert(0, "episode", np.arange(n))
            frame.insert(0, "seed", self.lane_seed(lane))
            frame.insert(0, "point", self.lane_point(lane))
            frames.append(frame)
        frame = pd.concat(frames, ignore_index=True)
        for column in ("length", "penalties"):
            frame[column] = frame[column].astype(np.int64)
        for column in ("terminated", "truncated", "success"):
            frame[column] = frame[column].astype(bool)
        return frame


def make_env(config: TrainConfig):
    """The env of `config`: `make(env, **env_kwargs)`, then its wrappers in order."""
    from qlearn.envs import make

    env = make(config.env, **config.env_kwargs)
    if config.wrappers:
        from qlearn.envs import wrappers

        for wrapper in config.wrappers:
            env = wrappers.from_config(env, wrapper)
    return env


def unwrap(env):
    """(the innermost env, the configs of the wrappers around it, innermost first)."""
    configs = []
    while hasattr(env, "wrapper_config"):
        configs.insert(0, env.wrapper_config())
        env = env.env
    return env, configs


def prepare(config: TrainConfig, env=None, points: list[dict[str, Any]] | None = None, network=None):
    """Validate `config` and build its env, grid points (`config.grid()` unless given) and agents
    (`network`: a deep agent's own network instead of the built-in one)."""
    validate(config)
    if env is None:
        env = make_env(config)
    spec = env.spec
    if spec.n_actions is None:
        raise QlearnError(
            f"{spec.id} has a continuous action space and {config.algo} picks one of finitely many actions; "
            "wrap it with qlearn.envs.wrappers.discrete_actions(env, n=5) (or pass --discrete-actions 5).")
    if not spec.is_tabular and not config.is_deep and config.algo != "random":
        raise QlearnError(
            f"{spec.id} has a continuous observation space {spec.obs_shape} and {config.algo} needs a "
            "Q-table over discrete states; discretize it first with qlearn.envs.wrappers.discretize "
            "(bins), or use a deep Q-network.")
    points = config.grid() if points is None else points
    if not points:
        raise QlearnError("The grid has no points: a hyperparameter is an empty list; give it at least one value.")
    n_steps = {p.get("n_step", config.dqn_config().n_step) for p in points} if config.is_deep else set()
    window = max(n_steps) if len(n_steps) > 1 else None  # a grid over n_step: one program, per-lane n
    agents = [agent_for(config, point, spec, network, window) for point in points]
    return env, points, agents


def initial_agent_states(config: TrainConfig, env, agents):
    """Fresh agent states [L] of every lane (grid point major, seed minor), from the same agent
    keys `init_lane` splits off each seed's key."""
    keys = jax.random.split(jax.random.key(config.seed), config.seeds)
    agent_keys = jax.vmap(lambda k: jax.random.split(k, 4)[2])(keys)
    if getattr(agents[0], "is_deep", False):
        # One compiled init for every lane, the points' numbers as inputs: a network's init is
        # many small ops (run eagerly, each compiles on its own), and a jit per point cost seconds.
        init = jax.jit(jax.vmap(lambda k, numbers: agents[0].init(k, env.spec, numbers)))
        return init(jnp.tile(agent_keys, len(agents)), deep_lane_numbers(config, agents))
    return stacked_points(stack, [jax.vmap(lambda k: a.init(k, env.spec))(agent_keys) for a in agents])


def deep_lane_numbers(config: TrainConfig, agents):
    """[L] the deep agents' numbers (`DQNNumbers`) lane by lane, grid point major."""
    return stacked_points(dqn_lib.stack_numbers, agents, config.seeds)


def stacked_points(stack_fn: Callable, *args):
    """`stack_fn(*args)`, which stacks the grid points' pytrees: a mismatch (schedules of unequal
    kinds) as one sentence."""
    try:
        return stack_fn(*args)
    except ValueError as error:
        raise QlearnError(f"These grid points cannot train together ({error}); keep schedules of one kind.") from None


def initial_lanes(config: TrainConfig, env, agents) -> Lane:
    """Every lane at the start of training: grid point major, seeds as common random numbers."""
    params = env.default_params
    keys = jax.random.split(jax.random.key(config.seed), config.seeds)
    lane_keys = jnp.tile(keys, len(agents))  # grid point major, the same seeds at every point
    if getattr(agents[0], "is_deep", False):
        # One compile that makes the networks and the lanes of every grid point together (two
        # cost seconds more); the points' numbers are its inputs.
        start = jax.jit(jax.vmap(lambda k, n: init_lane(env, agents[0], params, k, config.episodes, numbers=n)))
        return start(lane_keys, deep_lane_numbers(config, agents))
    # The agent states are made outside the compiled function and passed in, so one compiled
    # program starts the lanes of every grid point (a jit per point cost ~2.5 s each on Taxi).
    agent_states = initial_agent_states(config, env, agents)
    start = jax.jit(jax.vmap(lambda k, s: init_lane(env, agents[0], params, k, config.episodes, s)))
    return start(lane_keys, agent_states)


def train(config: TrainConfig | None = None, *, env=None, resume: Lane | None = None,
          chunk_log: list | None = None, on_chunk: Callable | None = None,
          points: list[dict[str, Any]] | None = None, network=None, **overrides) -> TrainResult:
    """Train every grid point on every seed in one compiled program.

    Args:
        config: a `TrainConfig`; keyword `overrides` replace its fields (or build one).
        env: an env object to use instead of making `config.env`, or an env id (which then
            replaces `config.env`, as `train(env="Taxi-v4", episodes=...)` reads).
        resume: lanes from a checkpoint (`qlearn.runs`) to carry on from.
        chunk_log: the log of the chunks already run, when resuming.
        on_chunk: called after each chunk as `on_chunk(result)` with the result so far (for
            progress bars and checkpoints); returning True stops training.
        points: the grid points to train (full dicts of GRID_PARAMS) instead of `config.grid()`,
            e.g. random-search samples, which are not a product of lists.
        network: a deep agent's network instead of the built-in MLP: any Flax module mapping
            [B, *obs_shape] observations to [B, n_actions] values, or a `KerasQNetwork`.

    Returns:
        a `TrainResult`; a list of them, one per combination, when structural `dqn` fields are
        lists (their lanes cannot stack: each is its own program, run one after another).
    """
    began = time.perf_counter()
    config = resolve_config(config, env, overrides)
    structures = dqn_lib.structural_grid(config.dqn) if config.is_deep and config.dqn is not None else None
    if structures is not None:
        if resume is not None:
            raise QlearnError("resume continues the lanes of one program, and a list in a structural dqn field "
                              "makes one program per value; resume each value's run on its own.")
        return [train(dataclasses.replace(config, dqn=dqn), env=env, on_chunk=on_chunk, points=points,
                      network=network) for dqn in structures]
    env, points, agents = prepare(config, None if isinstance(env, str) else env, points, network)
    if getattr(env, "is_host", False):
        from qlearn.host import train_host

        return train_host(config, env, points, agents, on_chunk=on_chunk)
    params = env.default_params
    lanes = place_lanes(initial_lanes(config, env, agents) if resume is None else resume)
    tracker = (SolveTracker(config, env.spec, native_returns(config, env, agents[0], params, lanes.agent), began)
               if config.is_deep else None)
    started = time.perf_counter()
    compiled, lanes = compile_chunk(env, agents[0], config.episodes, chunk_length(config), lanes, params,
                                    config.steps)
    result = TrainResult(config=config, points=points, env=env, agents=agents, lanes=lanes,
                         chunk_log=list(chunk_log or []), compile_seconds=time.perf_counter() - started,
                         train_seconds=sum(c["seconds"] for c in chunk_log or []))
    block = block_steps(agents[0])
    previous, blocks = None, 0
    while not finished(config, result):
        started = time.perf_counter()
        done_before = result.episodes_done
        blocks = blocks_for_next_chunk(config, done_before, previous, blocks, block,
                                       np.asarray(result.lanes.agent.step))
        previous = done_before
        lanes, stats = compiled(result.lanes, params, jnp.int32(blocks))
        done = np.asarray(lanes.episodes_done)  # waits for the chunk to finish
        seconds = time.perf_counter() - started
        result.lanes = lanes
        result.train_seconds += seconds
        result.chunk_log.append(_chunk_entry(stats, done, seconds))
        if tracker is not None:
            result.stopped_early = tracker.evaluate(result)
        elif config.target_return is not None and not result.stopped_early:
            recent = np.asarray(recent_mean_return(lanes))
            result.stopped_early = bool(np.all(recent >= config.target_return))
        if (on_chunk is not None and on_chunk(result)) or result.stopped_early:
            break
    return result


def resolve_config(config: TrainConfig | None, env, overrides: dict[str, Any]) -> TrainConfig:
    """The config `train` runs: `config` with `overrides` (DQNConfig fields go into `dqn`), and
    the env actually trained on recorded, so the run can be rebuilt."""
    overrides = dict(overrides)
    if isinstance(env, str):  # `env` is both an argument and a config field: an id means the field
        overrides["env"] = env
    config = config or TrainConfig()
    dqn_names = {f.name for f in dataclasses.fields(DQNConfig)} - {f.name for f in dataclasses.fields(TrainConfig)}
    dqn_overrides = {k: overrides.pop(k) for k in list(overrides) if k in dqn_names}
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(TrainConfig)})
    if unknown:
        raise QlearnError(f"train() got unknown option(s) {', '.join(unknown)}; see qlearn.TrainConfig and "
                          "qlearn.agents.dqn.DQNConfig for the options.")
    config = dataclasses.replace(config, **overrides)
    if dqn_overrides:
        config = dataclasses.replace(config, dqn=dataclasses.replace(config.dqn_config(), **dqn_overrides))
    if env is not None and not isinstance(env, str):
        base, wrappers = unwrap(env)
        config = dataclasses.replace(config, env=base.spec.id, env_kwargs=dict(base.spec.kwargs), wrappers=wrappers)
    return config


def finished(config: TrainConfig, result: TrainResult) -> bool:
    """Every lane has used its budget: its episodes, or its env steps."""
    if bool(np.all(result.episodes_done >= config.episodes)):
        return True
    return config.steps is not None and bool(np.all(np.asarray(result.lanes.agent.step) >= config.steps))


def solve_threshold(config: TrainConfig, spec) -> float | None:
    """The mean greedy return that counts as solved: `target_return`, else Gymnasium's threshold."""
    return config.target_return if config.target_return is not None else spec.reward_threshold


def native_returns(config: TrainConfig, env, agent, params, states) -> Callable:
    """`returns(states [L]) -> [L, solve_episodes]` greedy returns of every lane on a native env:
    one compiled, vmapped rollout program, on fresh evaluation keys at each call.

    The program compiles in a background thread, started here (`states`: lanes' agent states of
    the right shapes): XLA compiles without holding Python's lock, so on a multi-core CPU it
    overlaps the training program's compile and first chunk instead of adding seconds after them.
    """
    from concurrent.futures import ThreadPoolExecutor

    from qlearn.evaluation import rollouts

    episodes = config.solve_episodes
    n_lanes = jax.tree.leaves(states)[0].shape[0]
    lane_returns = jax.jit(jax.vmap(lambda s, k: rollouts(env, agent, s, params, k, episodes)["return"]))
    key = jax.random.key(config.seed + 1_000_003)  # evaluation episodes, apart from training's
    keys = jax.random.split(key, n_lanes)
    pool = ThreadPoolExecutor(max_workers=1)
    compiling = pool.submit(lambda: lane_returns.lower(states, keys).compile())
    pool.shutdown(wait=False)  # the thread ends when the compile does

    def returns(states):
        nonlocal key
        key, now = jax.random.split(key)
        return np.asarray(compiling.result()(states, jax.random.split(now, n_lanes)))

    return returns


class SolveTracker:
    """Greedy evaluations of a deep agent during training: best parameters and early stop.

    After each chunk every lane's greedy policy plays `solve_episodes` episodes (`returns`: the
    native path's compiled rollouts, or the host path's vector env); a lane's parameters are kept
    when they beat its best so far; training stops once every lane has been solved at some
    evaluation (its best parameters then are solved ones, whatever later training did to the
    network).
    """

    def __init__(self, config: TrainConfig, spec, returns: Callable, began: float):
        self.config, self.began = config, began
        self.threshold = solve_threshold(config, spec)
        self.returns = returns

    def evaluate(self, result: TrainResult) -> bool:
        """Evaluate every lane, update the result's best/solved records; True when all solved."""
        n_lanes = result.n_lanes
        states = result.lanes.agent
        mean = np.asarray(self.returns(states)).mean(axis=1)
        steps = np.asarray(states.step)
        seconds = time.perf_counter() - self.began
        result.eval_log.append({"step": steps.tolist(), "seconds": seconds, "mean_return": mean.tolist()})
        if result.best_return is None:
            result.best_return = np.full(n_lanes, -np.inf)
            result.solved_seconds = np.full(n_lanes, np.nan)
            result.solved_step = np.full(n_lanes, -1, np.int64)
            result.best_params = states.params
        better = mean > result.best_return
        result.best_return = np.where(better, mean, result.best_return)
        result.best_params = jax.tree.map(
            lambda new, old: jnp.where(better.reshape(-1, *[1] * (new.ndim - 1)), new, old),
            states.params, result.best_params)
        if self.threshold is None:
            return False
        newly = (mean >= self.threshold) & (result.solved_step < 0)
        result.solved_seconds = np.where(newly, seconds, result.solved_seconds)
        result.solved_step = np.where(newly, steps, result.solved_step)
        return bool(np.all(result.solved_step >= 0))


def _chunk_entry(stats: dict, episodes_done: np.ndarray, seconds: float) -> dict[str, Any]:
    """One JSON-friendly row of the chunk log (lane means, and the max of max |dQ|)."""
    entry = {"seconds": seconds, "episodes_done_min": int(episodes_done.min()),
             "episodes_done_mean": float(episodes_done.mean()), "steps": int(np.asarray(stats["step"]).sum())}
    for name in ("epsilon", "alpha"):
        if name in stats:
            entry[name] = float(np.mean(stats[name]))
    if "max_abs_dq" in stats:
        entry["max_abs_dq"] = float(np.max(stats["max_abs_dq"]))
        entry["max_abs_dq_per_lane"] = np.asarray(stats["max_abs_dq"]).astype(float).tolist()
    return entry
