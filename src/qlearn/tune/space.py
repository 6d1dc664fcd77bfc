"""The search space: names of GRID_PARAMS mapped to lists of values or `Range`s; grid and random points."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np

from qlearn.errors import QlearnError
from qlearn.training.config import GRID_PARAMS


# Allowed values of each tunable hyperparameter: (low, high, low is allowed, high is allowed).
LIMITS = {"alpha": (0.0, 1.0, True, True), "gamma": (0.0, 1.0, True, True), "epsilon": (0.0, 1.0, True, True),
          "epsilon_min": (0.0, 1.0, True, True), "epsilon_decay": (0.0, 1.0, False, True),
          "temperature": (0.0, math.inf, False, False), "initial_q": (-math.inf, math.inf, False, False)}


# -- the search space ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Range:
    """A continuous interval to sample from (uniformly, or log-uniformly when `log`)."""

    low: float
    high: float
    log: bool = False

    def __str__(self) -> str:
        return f"{self.low:g}:{self.high:g}{':log' if self.log else ''}"


def parse_space_value(name: str, text: str) -> list[float] | Range:
    """`0.1,0.5,0.9` -> a list; `0.05:1.0` or `0.01:1.0:log` -> a Range (as typed after NAME=)."""
    text = text.strip()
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


def parse_grid(pairs: list[str]) -> dict[str, list[float] | Range]:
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


def validate_space(space: dict[str, Any]) -> dict[str, list[float] | Range]:
    """Check names and values of a search space; lists and Ranges, numbers as one-value lists."""
    if not isinstance(space, dict) or not space:
        raise QlearnError("The search space is empty; give e.g. --grid alpha=0.1,0.5,0.9 gamma=0.6,0.9,0.99.")
    checked = {}
    for name, value in space.items():
        if name not in GRID_PARAMS:
            raise QlearnError(f"Unknown hyperparameter {name!r}; the tunable ones are {', '.join(GRID_PARAMS)}.")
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
            value = [float(item) for item in value]
        checked[name] = value
    return checked


def grid_points(space: dict[str, Any]) -> list[dict[str, float]]:
    """Every combination of a space of lists (the first name varies slowest)."""
    ranged = [f"{name}={value}" for name, value in space.items() if isinstance(value, Range)]
    if ranged:
        raise QlearnError(f"{ranged[0]} is a range; a grid needs lists of values (alpha=0.1,0.5,0.9), "
                          "or use --search random or --backend optuna.")
    import itertools

    names = list(space)
    return [dict(zip(names, combo)) for combo in itertools.product(*(space[n] for n in names))]


def random_points(space: dict[str, Any], n_trials: int, seed: int = 0) -> list[dict[str, float]]:
    """`n_trials` configs drawn independently: ranges (log-)uniformly, lists uniformly."""
    rng = np.random.default_rng(seed)
    points = []
    for _ in range(n_trials):
        point = {}
        for name, value in space.items():
            if isinstance(value, Range) and value.log:
                point[name] = float(np.exp(rng.uniform(np.log(value.low), np.log(value.high))))
            elif isinstance(value, Range):
                point[name] = float(rng.uniform(value.low, value.high))
            else:
                point[name] = float(value[rng.integers(len(value))])
        points.append(point)
    return points
