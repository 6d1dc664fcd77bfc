"""The search space: tunable names mapped to lists of values or `Range`s; grid and random points;
the default space of each algorithm (`DEFAULT_SPACES`).

What a name may search depends on the algorithm (`tunable_names`):

- tabular rules: GRID_PARAMS (alpha, gamma, epsilon, its decay and floor, temperature, initial_q);
- q-network and dqn: gamma, epsilon, epsilon_decay, epsilon_min and the DQN's numbers
  (`NUMERIC_FIELDS`: learning_rate, target_update, tau, exploration_fraction, n_step), which are
  array axes of ONE compiled program; and its structural fields (hidden, dueling, batch_size, ...),
  categorical lists only, each value a program of its own (`by_structure`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np

from qlearn.agents.algos import DEEP_ALGOS
from qlearn.agents.dqn_config import NUMERIC_FIELDS, DQNConfig, validate_dqn
from qlearn.errors import QlearnError
from qlearn.training.config import GRID_PARAMS, TrainConfig


# Allowed values of each tunable number: (low, high, low is allowed, high is allowed).
LIMITS = {"alpha": (0.0, 1.0, True, True), "gamma": (0.0, 1.0, True, True), "epsilon": (0.0, 1.0, True, True),
          "epsilon_min": (0.0, 1.0, True, True), "epsilon_decay": (0.0, 1.0, False, True),
          "temperature": (0.0, math.inf, False, False), "initial_q": (-math.inf, math.inf, False, False),
          "learning_rate": (0.0, math.inf, False, False), "tau": (0.0, 1.0, False, True),
          "exploration_fraction": (0.0, 1.0, True, True), "target_update": (0.0, math.inf, True, False),
          "n_step": (1.0, math.inf, True, False)}
# Tunable numbers that are whole (a Range of them samples integers).
WHOLE_NUMBERS = ("target_update", "n_step")
# The tabular-only hyperparameters a deep agent does not read.
TABULAR_ONLY = ("alpha", "temperature", "initial_q")
# The DQNConfig fields that shape the program: a list of them is one program per value.
STRUCTURAL_FIELDS = tuple(f.name for f in dataclasses.fields(DQNConfig) if f.name not in NUMERIC_FIELDS)
GAMMAS = [0.9, 0.95, 0.98, 0.99, 0.995, 0.999]


# -- the search space ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Range:
    """A continuous interval to sample from (uniformly, or log-uniformly when `log`)."""

    low: float
    high: float
    log: bool = False

    def __str__(self) -> str:
        return f"{self.low:g}:{self.high:g}{':log' if self.log else ''}"


# The default search space of each algorithm, for Optuna and random search without a grid (rl-zoo
# users expect one). Ranges are sampled (log-)uniformly, lists are categorical choices.
#   tabular rules: the step size, the discount, the exploration rate;
#   q-network (chapter 5's linear Q on one-hot states, plain SGD): its step size and discount;
#   dqn: as rl-zoo's DQN space, on the numbers that vmap (one program per trial, every trial the
#   same program, so the compilation cache compiles it once).
DEFAULT_SPACES: dict[str, dict[str, list | Range]] = {
    "tabular": {"alpha": Range(0.01, 1.0, log=True), "gamma": GAMMAS, "epsilon": Range(0.01, 0.5, log=True)},
    "q-network": {"learning_rate": Range(0.01, 1.0, log=True), "gamma": GAMMAS},
    "dqn": {"learning_rate": Range(1e-5, 1e-2, log=True), "gamma": GAMMAS,
            "target_update": [100, 250, 500, 1000, 2000], "exploration_fraction": Range(0.05, 0.5),
            "epsilon_min": Range(0.0, 0.1)},
    # td3, sac: the numbers their lanes hold (learning rate, Polyak tau, discount), one program.
    "td3": {"learning_rate": Range(1e-4, 3e-3, log=True), "gamma": GAMMAS, "tau": Range(0.001, 0.05, log=True)},
    "sac": {"learning_rate": Range(1e-4, 3e-3, log=True), "gamma": GAMMAS, "tau": Range(0.001, 0.05, log=True)},
    # pqn: the numbers that vmap and PQN uses (it has no target network to tune).
    "pqn": {"learning_rate": Range(1e-5, 1e-2, log=True), "gamma": GAMMAS, "exploration_fraction": Range(0.05, 0.5),
            "epsilon_min": Range(0.0, 0.1)},
}


def default_space(algo: str) -> dict[str, list | Range]:
    """The documented default search space of `algo` (`DEFAULT_SPACES`)."""
    if algo == "random":
        raise QlearnError("The random baseline has no hyperparameters to tune; pick a learning algo such as "
                          "q-learning or dqn.")
    return dict(DEFAULT_SPACES[algo if algo in DEEP_ALGOS else "tabular"])


def tunable_names(algo: str) -> tuple[str, ...]:
    """The names `algo`'s search space may hold (see the module docstring)."""
    if algo not in DEEP_ALGOS:
        return GRID_PARAMS
    return (*(n for n in GRID_PARAMS if n not in TABULAR_ONLY), *NUMERIC_FIELDS, *STRUCTURAL_FIELDS)


# -- structural values: categorical, typed by the DQNConfig field ----------------------------------
_DQN_DEFAULTS = {f.name: f.default for f in dataclasses.fields(DQNConfig)}


def parse_layers(text: str) -> tuple[int, ...]:
    """`64x64` -> (64, 64): one `hidden` choice, its layer sizes joined by x."""
    return tuple(int(part) for part in text.lower().split("x"))


def structural_value(name: str, value):
    """One choice of a structural DQNConfig field in the field's type (`hidden` as a tuple of
    layer sizes, `64x64` or [64, 64] or 64); raises ValueError for a value of another type."""
    default = _DQN_DEFAULTS[name]
    if name == "hidden":
        if isinstance(value, str):
            return parse_layers(value)
        return tuple(int(v) for v in value) if isinstance(value, (list, tuple)) else (int(value),)
    if isinstance(default, bool):
        if isinstance(value, str) and value.lower() in ("true", "false", "yes", "no", "1", "0"):
            return value.lower() in ("true", "yes", "1")
        if isinstance(value, bool):
            return value
        raise ValueError(value)
    if value is None or (isinstance(value, str) and value.lower() == "none"):
        if name == "max_grad_norm":
            return None
        raise ValueError(value)
    if isinstance(default, int):
        number = float(value)
        if number != int(number):
            raise ValueError(value)
        return int(number)
    return type(default)(value)


def parse_space_value(name: str, text: str) -> list | Range:
    """`0.1,0.5,0.9` -> a list; `0.05:1.0` or `0.01:1.0:log` -> a Range (as typed after NAME=);
    a structural field's comma list of choices in its type (`hidden=64x64,32`, `dueling=true,false`)."""
    text = text.strip()
    if name in STRUCTURAL_FIELDS:
        return [part.strip() for part in text.split(",") if part.strip()]  # typed by `validate_space`
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] not in ("log", "uniform")):
                raise ValueError
            return Range(float(parts[0]), float(parts[1]), log=len(parts) == 3 and parts[2] == "log")
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"{name}={text} is neither a comma list of numbers (0.1,0.5) nor a range "
                          "(0.05:1.0 or 0.01:1.0:log).") from None
    if not values:
        raise QlearnError(f"{name}= has no values; give e.g. {name}=0.1,0.5,0.9.")
    return values


def parse_grid(pairs: list[str]) -> dict[str, list | Range]:
    """`["alpha=0.1,0.5", "gamma=0.9:0.99"]` -> a search space."""
    space = {}
    for pair in pairs:
        if "=" not in pair:
            raise QlearnError(f"--grid {pair!r} is not NAME=VALUES; e.g. --grid alpha=0.1,0.5,0.9 gamma=0.6,0.9.")
        name, text = pair.split("=", 1)
        space[name.strip()] = parse_space_value(name.strip(), text)
    return space


def _check_value(name: str, value: float) -> None:
    low, high, low_ok, high_ok = LIMITS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or math.isnan(value):
        raise QlearnError(f"{name} values must be numbers, got {value!r}.")
    if value < low or value > high or (value == low and not low_ok) or (value == high and not high_ok):
        interval = f"{'[' if low_ok else '('}{low:g}, {high:g}{']' if high_ok else ')'}"
        raise QlearnError(f"{name}={value!r} is outside its allowed range {interval}.")
    if name in WHOLE_NUMBERS and value != int(value):
        raise QlearnError(f"{name} counts steps, so its values must be whole numbers, got {value!r}.")


def _checked_structural(name: str, value) -> list:
    """A structural field's choices, typed (`structural_value`), as one sentence when one is not."""
    if isinstance(value, Range) or isinstance(value, str) and ":" in value:
        raise QlearnError(f"{name} shapes the compiled program, so it takes a list of choices (one program each), "
                          f"not a range; e.g. {name}={_example(name)}.")
    values = value if isinstance(value, list) else [value]
    if name == "hidden" and values and all(isinstance(v, (int, np.integer)) for v in values):
        values = [[v] for v in values]  # hidden=[32, 64]: one layer of 32 or of 64 units
    if not values:
        raise QlearnError(f"{name} has no values; give e.g. {name}={_example(name)}.")
    try:
        return [structural_value(name, v) for v in values]
    except (TypeError, ValueError):
        raise QlearnError(f"{name}={value!r} is not a list of {name} values; e.g. {name}={_example(name)}.") from None


def _example(name: str) -> str:
    default = _DQN_DEFAULTS[name]
    if name == "hidden":
        return "64x64,32"
    if isinstance(default, bool):
        return "true,false"
    return f"{default},{default * 2}" if isinstance(default, (int, float)) else str(default)


def validate_space(space: dict[str, Any], algo: str = "q-learning") -> dict[str, list | Range]:
    """Check names and values of `algo`'s search space; lists and Ranges, numbers as one-value
    lists, whole-number fields as ints, structural fields' choices in their types."""
    if not isinstance(space, dict) or not space:
        raise QlearnError("The search space is empty; give e.g. --grid alpha=0.1,0.5,0.9 gamma=0.6,0.9,0.99, or "
                          "use --backend optuna (which has a default space per algo).")
    names = tunable_names(algo)
    checked = {}
    for name, value in space.items():
        if name not in names:
            raise QlearnError(f"Unknown hyperparameter {name!r}; the tunable ones are {', '.join(names)} (for {algo}).")
        if name in STRUCTURAL_FIELDS:
            checked[name] = _checked_structural(name, value)
            continue
        if isinstance(value, str):
            value = parse_space_value(name, value)
        elif isinstance(value, tuple) and len(value) == 2:
            value = Range(float(value[0]), float(value[1]))
        elif not isinstance(value, (list, Range)):
            value = [value]
        if isinstance(value, Range):
            _check_value(name, value.low)
            _check_value(name, value.high)
            if value.low >= value.high:
                raise QlearnError(f"{name}={value} is an empty range; the low end must be below the high end.")
            if value.log and value.low <= 0:
                raise QlearnError(f"{name}={value} is log-scaled, so its low end must be above 0.")
        else:
            if not value:
                raise QlearnError(f"{name} has no values; give e.g. {name}=0.1,0.5,0.9.")
            for item in value:
                _check_value(name, item)
            value = [int(item) if name in WHOLE_NUMBERS else float(item) for item in value]
        checked[name] = value
    return checked


def grid_points(space: dict[str, Any]) -> list[dict[str, Any]]:
    """Every combination of a space of lists (the first name varies slowest)."""
    ranged = [f"{name}={value}" for name, value in space.items() if isinstance(value, Range)]
    if ranged:
        raise QlearnError(f"{ranged[0]} is a range; a grid needs lists of values (alpha=0.1,0.5,0.9), "
                          "or use --search random or --backend optuna.")
    names = list(space)
    return [dict(zip(names, combo)) for combo in itertools.product(*(space[n] for n in names))]


def sample_range(name: str, value: Range, u: float) -> float | int:
    """The value of `value` at the uniform `u` in [0, 1): (log-)linear, rounded for whole numbers."""
    if value.log:
        x = float(np.exp(np.log(value.low) + u * (np.log(value.high) - np.log(value.low))))
    else:
        x = float(value.low + u * (value.high - value.low))
    return int(round(x)) if name in WHOLE_NUMBERS else x


def random_points(space: dict[str, Any], n_trials: int, seed: int = 0) -> list[dict[str, Any]]:
    """`n_trials` configs drawn independently: ranges (log-)uniformly, lists uniformly."""
    rng = np.random.default_rng(seed)
    points = []
    for _ in range(n_trials):
        point = {}
        for name, value in space.items():
            if isinstance(value, Range):
                point[name] = sample_range(name, value, rng.uniform())
            else:
                point[name] = value[rng.integers(len(value))]
        points.append(point)
    return points


def split_point(point: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the point's structural DQNConfig values, its other values: the lanes' numbers)."""
    structure = {k: v for k, v in point.items() if k in STRUCTURAL_FIELDS}
    return structure, {k: v for k, v in point.items() if k not in structure}


def with_structure(config: TrainConfig, structure: dict[str, Any]) -> TrainConfig:
    """`config` with a program's structural `dqn` values, checked (one sentence if impossible)."""
    if not structure:
        return config
    dqn = dataclasses.replace(config.dqn_config(), **structure)
    validate_dqn(dqn)
    return dataclasses.replace(config, dqn=dqn)


def by_structure(points: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """The points grouped into programs, one per structure, in the order each structure first
    appears (a grid over numbers only is one group)."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for point in points:
        groups.setdefault(tuple(sorted(split_point(point)[0].items())), []).append(point)
    return list(groups.values())
