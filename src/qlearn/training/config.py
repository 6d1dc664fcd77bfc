"""What defines a training run (`TrainConfig`), its validation and its grid, importable without JAX.

A config may hold `qlearn.schedules.Schedule`s (which are JAX pytrees). This module never imports
that module: a Schedule can only exist once `qlearn.schedules` is loaded, so `is_schedule` looks
for the class in `sys.modules`, and `schedule_from_dict` imports it only when it has to build one.
"""

from __future__ import annotations

import dataclasses
import itertools
import numbers
import sys
from typing import Any


from qlearn.agents.algos import ALGOS, CONTINUOUS_ALGOS, DEEP_ALGOS, EXPLORATIONS, Q_DTYPES, TABULAR_RULES, TIE_BREAKS
from qlearn.agents.continuous_config import ContinuousConfig, replay_defaults
from qlearn.agents.dqn_config import NUMERIC_FIELDS, DQNConfig, q_network_config
from qlearn.agents.pqn_config import PQNConfig
from qlearn.errors import QlearnError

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
    (`qlearn.agents.dqn_config.NUMERIC_FIELDS`: learning_rate, target_update, tau,
    exploration_fraction, n_step); a list in any other `dqn` field (`hidden=[(32,), (64, 64)]`,
    `dueling=[False, True]`) is one program per combination, and `train` returns a list of results.

    Attributes:
        env: environment id (Gymnasium's ids and older aliases).
        env_kwargs: the env's own keyword arguments (`is_slippery`, `map_name`, ...).
        wrappers: wrappers applied to the env in order, each a dict such as
            {"kind": "discretize", "bins": [6, 6, 12, 12]} or {"kind": "discrete_actions", "n": 5}
            (see `qlearn.envs.wrappers`).
        algo: "q-learning", "sarsa", "expected-sarsa", "double-q", "random", "q-network", "dqn",
            or for continuous (Box) actions "td3" or "sac".
        episodes: episodes each seed trains for (deep agents: at most; `steps` may end it first).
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
        q_dtype: the Q-table's precision, "float32" or "float64" (tabular algos; NumPy's default,
            as the book's table; the run's programs then trace in JAX's x64 mode, scoped to them).
        eval_episodes: greedy evaluation episodes per seed after training (default: 1,000 on a
            native env, 100 on a host env, whose episodes step in Python; see
            `qlearn.evaluation.default_eval_episodes`).
        target_return: stop early once every lane's mean return over its last 100 episodes
            reaches this; None trains all episodes.
        chunk_steps: env steps per lane in one compiled call (progress and checkpoint period).
        steps: env steps each seed trains for (all its parallel envs together); None: no step
            budget. The usual budget of a deep agent.
        eval_every: env steps per lane between greedy evaluations during training (deep agents;
            None: after every chunk). Each evaluation plays `solve_episodes` episodes per lane,
            keeps each lane's best parameters, and stops training once every lane is solved.
        solve_episodes: greedy episodes of each evaluation during training (Gymnasium's "solved"
            is a mean return over 100 episodes).
        dqn: the deep agent's parts and sizes (`qlearn.agents.dqn_config.DQNConfig`, or a dict of
            some of its fields, which update the algo's defaults); None: defaults.
        preset: the name of the preset this config started from (`qlearn.presets`), for the record.
        continuous: TD3's and SAC's own settings (`qlearn.agents.continuous_config.ContinuousConfig`,
            or a dict of some of its fields); None: defaults. Their replay and network settings
            are `dqn`'s fields.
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
    q_dtype: str = "float32"
    eval_episodes: int | None = None
    target_return: float | None = None
    chunk_steps: int = 64 * BLOCK_STEPS
    steps: int | None = None
    eval_every: int | None = None
    solve_episodes: int = 100
    dqn: DQNConfig | None = None
    preset: str | None = None
    continuous: ContinuousConfig | None = None

    def __post_init__(self):
        if isinstance(self.dqn, dict):  # `train(dqn={"buffer_size": 2000})`: the algo's defaults, updated
            object.__setattr__(self, "dqn", dqn_config_from_mapping(self.dqn, self.algo))
        if isinstance(self.continuous, dict):
            object.__setattr__(self, "continuous", continuous_config_from_mapping(self.continuous))

    @property
    def is_deep(self) -> bool:
        """Whether the algo is a deep agent (what `qlearn.training.kinds.kind_of` picks the kind by)."""
        return self.algo in DEEP_ALGOS

    def dqn_config(self) -> DQNConfig:
        """The deep agent's config: `dqn`, or the algo's default (chapter 5's Q-network, a DQN)."""
        if self.dqn is not None:
            return self.dqn
        return default_deep_config(self.algo)

    def continuous_config(self) -> ContinuousConfig:
        """TD3's and SAC's own settings: `continuous`, or the defaults."""
        return ContinuousConfig() if self.continuous is None else self.continuous

    def hyperparameters(self) -> dict[str, Any]:
        """The values a grid point holds, as this config gives them (numbers or lists): GRID_PARAMS,
        and for a deep agent its numeric `dqn` fields (`NUMERIC_FIELDS`)."""
        values = {name: getattr(self, name) for name in GRID_PARAMS}
        if self.is_deep:
            values.update({name: getattr(self.dqn_config(), name) for name in NUMERIC_FIELDS})
        return values

    def grid(self) -> list[dict[str, Any]]:
        """One dict of hyperparameters per grid point (a single point when nothing is a list)."""
        values = self.hyperparameters()
        listed = [name for name, v in values.items() if isinstance(v, (list, tuple))]
        points = []
        for combo in itertools.product(*(values[name] for name in listed)):
            points.append({**values, **dict(zip(listed, combo))})
        return points

    def at_point(self, point: dict[str, Any]) -> "TrainConfig":
        """The config of one grid point: its GRID_PARAMS as fields, a deep agent's numeric fields
        (`NUMERIC_FIELDS`) in `dqn`; names of neither are refused by `dataclasses.replace`."""
        dqn_values = {k: v for k, v in point.items() if k in NUMERIC_FIELDS}
        config = dataclasses.replace(self, **{k: v for k, v in point.items() if k not in NUMERIC_FIELDS})
        if not dqn_values:
            return config
        return dataclasses.replace(config, dqn=dataclasses.replace(config.dqn_config(), **dqn_values))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (schedules as dicts)."""
        out = dataclasses.asdict(self)
        for name in GRID_PARAMS:
            if is_schedule(getattr(self, name)):
                out[name] = schedule_to_dict(getattr(self, name))
        if self.dqn is not None:
            out["dqn"] = self.dqn.to_dict()
        if self.continuous is not None:
            out["continuous"] = self.continuous.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        data = dict(data)
        for name in GRID_PARAMS:
            if isinstance(data.get(name), dict):
                data[name] = schedule_from_dict(data[name])
        if isinstance(data.get("dqn"), dict):
            data["dqn"] = deep_config_class(data.get("algo", "")).from_dict(data["dqn"])
        if isinstance(data.get("continuous"), dict):
            data["continuous"] = ContinuousConfig.from_dict(data["continuous"])
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def dqn_config_from_mapping(fields: dict[str, Any], algo: str) -> DQNConfig:
    """The algo's default DQNConfig (chapter 5's Q-network for "q-network") with `fields` replaced;
    a name that is not a DQNConfig field is refused in one sentence listing the valid ones."""
    cls = deep_config_class(algo)
    valid = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(str(name) for name in fields if name not in valid)
    if unknown:
        raise QlearnError(f"dqn got unknown field(s) {', '.join(unknown)}; the {cls.__name__} fields are "
                          f"{', '.join(valid)}.")
    return dataclasses.replace(default_deep_config(algo), **fields)


def deep_config_class(algo: str) -> type[DQNConfig]:
    """The config class of a deep algo's `dqn` field: PQNConfig for pqn, else DQNConfig."""
    return PQNConfig if algo == "pqn" else DQNConfig


def default_deep_config(algo: str) -> DQNConfig:
    """The settings a deep `algo` starts from: chapter 5's Q-network, PQN's, a DQN's, or TD3's and
    SAC's replay and networks (`qlearn.agents.continuous_config.replay_defaults`)."""
    if algo in CONTINUOUS_ALGOS:
        return replay_defaults(algo)
    return q_network_config() if algo == "q-network" else deep_config_class(algo)()


def continuous_config_from_mapping(fields: dict[str, Any]) -> ContinuousConfig:
    """ContinuousConfig() with `fields` replaced; an unknown name is refused in one sentence."""
    valid = [f.name for f in dataclasses.fields(ContinuousConfig)]
    unknown = sorted(str(name) for name in fields if name not in valid)
    if unknown:
        raise QlearnError(f"continuous got unknown field(s) {', '.join(unknown)}; the ContinuousConfig fields are "
                          f"{', '.join(valid)}.")
    return dataclasses.replace(ContinuousConfig(), **fields)


def is_schedule(value) -> bool:
    """Whether `value` is a `qlearn.schedules.Schedule` (none can exist before that module loads)."""
    schedules = sys.modules.get("qlearn.schedules")
    return schedules is not None and isinstance(value, schedules.Schedule)


def schedule_to_dict(s) -> dict[str, Any]:
    return {"kind": s.kind, "per": s.per, "start": float(s.start), "end": float(s.end), "rate": float(s.rate)}


def schedule_from_dict(d: dict[str, Any]):
    """The `Schedule` a `schedule_to_dict` dict describes (imports JAX: a schedule is a pytree)."""
    import jax.numpy as jnp

    from qlearn.schedules import Schedule

    return Schedule(start=jnp.float32(d["start"]), end=jnp.float32(d["end"]), rate=jnp.float32(d["rate"]),
                    kind=d["kind"], per=d["per"])


def points_to_json(points: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Grid points with their schedules as dicts (run.json's "points")."""
    return [{k: (schedule_to_dict(v) if is_schedule(v) else v) for k, v in p.items()} for p in points]


# -- validation ----------------------------------------------------------------------------------
def _numbers(value) -> list[float]:
    """The plain numbers in a hyperparameter value (a number, list, or schedule's start/end)."""
    items = value if isinstance(value, (list, tuple)) else [value]
    out = []
    for item in items:
        if is_schedule(item):
            out += [float(item.start), float(item.end)]
        elif item is not None:
            out.append(item)
    return out


def validate(config: TrainConfig) -> None:
    """Refuse impossible settings with one sentence each (numbers checked against the `numbers`
    ABCs, which numpy's scalars join: this module imports no numpy, so `qlearn train --help` is quick)."""
    if config.algo not in ALGOS:
        raise QlearnError(f"Unknown algo {config.algo!r}; choose one of {', '.join(ALGOS)}.")
    for name in ("episodes", "seeds", "eval_episodes", "chunk_steps", "solve_episodes"):
        value = getattr(config, name)
        least = 0 if name == "eval_episodes" else 1
        if value is None and name == "eval_episodes":  # the env's own size
            continue
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < least:
            raise QlearnError(f"{name} must be a whole number >= {least}, got {value!r}.")
    for name in ("alpha", "gamma", "epsilon", "epsilon_min"):
        for v in _numbers(getattr(config, name)):
            if not isinstance(v, numbers.Real) or isinstance(v, bool) or not 0.0 <= v <= 1.0:
                raise QlearnError(f"{name} must be between 0 and 1, got {v!r}.")
    for v in _numbers(config.epsilon_decay):
        if not isinstance(v, numbers.Real) or not 0.0 < v <= 1.0:
            raise QlearnError(f"epsilon_decay is a factor per episode in (0, 1], got {v!r}; e.g. 0.999.")
    for v in _numbers(config.temperature):
        if not isinstance(v, numbers.Real) or v <= 0:
            raise QlearnError(f"temperature must be > 0, got {v!r}.")
    if config.exploration not in EXPLORATIONS:
        raise QlearnError(f"Unknown exploration {config.exploration!r}; choose epsilon-greedy, boltzmann or greedy.")
    decays = config.epsilon_decay if isinstance(config.epsilon_decay, (list, tuple)) else [config.epsilon_decay]
    if None in decays and len(set(d is None for d in decays)) > 1:
        raise QlearnError("epsilon_decay lists numbers and None together; give only decay factors, e.g. 1.0 for none.")
    if config.tie_break not in TIE_BREAKS:
        raise QlearnError(f"tie_break must be 'random' or 'first', got {config.tie_break!r}.")
    if config.q_dtype not in Q_DTYPES:
        raise QlearnError(f"q_dtype must be 'float32' or 'float64', got {config.q_dtype!r}.")
    if config.q_dtype != "float32" and config.algo not in TABULAR_RULES:
        raise QlearnError(f"q_dtype {config.q_dtype} is a Q-table's precision, and {config.algo} has no Q-table; "
                          f"drop --q-dtype, or use a tabular algo ({', '.join(TABULAR_RULES)}).")
    for name in ("steps", "eval_every"):
        value = getattr(config, name)
        if value is not None and (not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1):
            raise QlearnError(f"{name} must be a whole number >= 1 (or None), got {value!r}.")
    if config.continuous is not None and config.algo not in CONTINUOUS_ALGOS:
        raise QlearnError(f"continuous settings are TD3's and SAC's, and the algo is {config.algo}; use --algo td3 "
                          "or --algo sac, or drop them.")
    if config.is_deep and config.exploration != "epsilon-greedy":
        raise QlearnError(f"{config.algo} explores epsilon-greedily; got exploration {config.exploration!r}.")
