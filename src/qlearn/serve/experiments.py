"""What an experiment is: its arms, strategy, reward kind, wait time, default reward, burn-in, mode.

`parse_config(body)` checks a creation request and returns an `ExperimentConfig`, or raises a
`Refused(422, ...)` naming the one thing wrong. The config is stored as JSON and never changes;
only the status (active, paused, stopped) does.

The limits keep every number inside what the strategies' float32 state holds exactly enough: a
context value within +-CONTEXT_LIMIT (LinUCB adds x x^T per reward: 1e12 a step, far from
float32's 3e38 after billions), a reward within +-REWARD_LIMIT (its square summed likewise), at
most MAX_ARMS arms and MAX_FEATURES features. Types are strict: a string or a boolean is never a
number here.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import re

from qlearn.serve.keys import Refused

MODES = ("bandit", "apprentice", "ab")
REWARD_KINDS = ("clicks", "number")
STATUSES = ("active", "paused", "stopped")
CONTEXTUAL = ("linucb", "linear-thompson")
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
DECISION_ID = r"^[A-Za-z0-9][A-Za-z0-9._~-]{0,199}$"  # URL-unreserved characters: the reward URL carries it as is
DEFAULT_WAIT_SECONDS = 3600.0
MAX_WAIT_SECONDS = 366 * 86400.0
CONTEXT_LIMIT = 1e6
REWARD_LIMIT = 1e9
MAX_ARMS = 1000
MAX_FEATURES = 64
MAX_BURN_IN = 10**9


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """One experiment's fixed settings.

    Attributes:
        name: URL-safe id. arms: the arm ids, in the order of their indices 0..A-1.
        strategy: the simulator's spelling ("thompson", "ucb1", "epsilon-greedy:0.1", "linucb:1", ...).
        features: context feature names, in the order the contextual model reads them (may be
            given to a non-contextual strategy too: the contexts are then logged, not used).
        reward_kind: "clicks" (0 or 1) or "number" (in reward_range, inclusive).
        reward_wait_seconds: a reward later than this after its decision is stored, not learned.
        default_reward: learned for a decision still unrewarded at the end of the wait (None: none).
        burn_in: rewards learned before the strategy chooses; until then arms are drawn uniformly.
        mode: bandit (learn and exploit), apprentice (always the baseline arm, learning anyway) or
            ab (a fixed equal split).
        baseline: the apprentice mode's arm (default: the first).
        min_weight: in bandit mode, the least share of decisions each arm gets (0 to 1/A).
    """

    name: str
    arms: tuple[str, ...]
    strategy: str
    features: tuple[str, ...] = ()
    reward_kind: str = "clicks"
    reward_range: tuple[float, float] = (0.0, 1.0)
    reward_wait_seconds: float = DEFAULT_WAIT_SECONDS
    default_reward: float | None = 0.0
    burn_in: int = 0
    mode: str = "bandit"
    baseline: str = ""
    min_weight: float = 0.0

    @property
    def contextual(self) -> bool:
        return self.strategy.split(":")[0] in CONTEXTUAL

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    def arm_index(self, arm: str) -> int:
        return self.arms.index(arm)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "ExperimentConfig":
        data = json.loads(text)
        data["arms"], data["features"] = tuple(data["arms"]), tuple(data["features"])
        data["reward_range"] = tuple(data["reward_range"])
        return cls(**data)

    def public(self) -> dict:
        """The settings as the API shows them."""
        data = dataclasses.asdict(self)
        data["arms"], data["features"], data["reward_range"] = list(self.arms), list(self.features), \
            list(self.reward_range)
        return data


def _refuse(message: str):
    raise Refused(422, message)


def _finite(value, what: str, limit: float = math.inf) -> float:
    """`value` as a float if it is a number (not a string or boolean), finite and within +-limit."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _refuse(f"{what} must be a finite number, got {_short(value)}.")
    if abs(value) > limit:
        _refuse(f"{what} must lie within +-{limit:g}, got {value:g}; rescale it (e.g. to thousands or a log).")
    return float(value)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _names(values, what: str, most: int) -> tuple[str, ...]:
    """Unique ids, 1 to 200 characters each, at most `most` of them (checked in linear time)."""
    if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
        _refuse(f"{what} must be a list of ids (strings), got {_short(values)}.")
    if len(values) > most:
        _refuse(f"{what} has {len(values):,} ids; the limit is {most:,}.")
    names = tuple(values)
    duplicated = [n for n, count in collections.Counter(names).items() if count > 1]
    if duplicated:
        _refuse(f"{what} name {duplicated[0]!r} more than once; each must be unique.")
    if any(not n or len(n) > 200 for n in names):
        _refuse(f"{what} ids must be 1 to 200 characters long.")
    return names


def _check_strategy(spec, contextual_features: tuple) -> str:
    from qlearn.bandits import contextual, strategies
    from qlearn.errors import QlearnError

    if not isinstance(spec, str):
        _refuse(f"strategy must be a name such as thompson or epsilon-greedy:0.1, got {spec!r}.")
    name = spec.strip().lower().split(":")[0]
    try:
        if name in CONTEXTUAL:
            contextual.parse(spec)
            if not contextual_features:
                _refuse(f"strategy {spec} is contextual and needs features, the names of the context numbers.")
        else:
            strategies.parse(spec)
    except QlearnError as error:
        if isinstance(error, Refused):
            raise
        _refuse(f"{error} Contextual strategies: {', '.join(CONTEXTUAL)}.")
    return spec.strip().lower()


def parse_config(body: dict) -> ExperimentConfig:
    """An `ExperimentConfig` from a creation request's JSON body (a dict), checked field by field."""
    if not isinstance(body, dict):
        _refuse("the body must be a JSON object with name, arms and strategy.")
    known = {f.name for f in dataclasses.fields(ExperimentConfig)}
    unknown = sorted(set(body) - known)
    if unknown:
        _refuse(f"unknown field {unknown[0]!r}; the fields are {', '.join(sorted(known))}.")
    for field in ("name", "arms", "strategy"):
        if field not in body:
            _refuse(f"the field {field!r} is required (name, arms and strategy are).")
    name = body["name"]
    if not isinstance(name, str) or not NAME.match(name):
        _refuse(f"name {name!r} must be 1 to 64 letters, digits, '.', '_' or '-', starting with a letter or digit.")
    arms = _names(body["arms"], "arms", MAX_ARMS)
    if len(arms) < 2:
        _refuse(f"an experiment needs at least 2 arms, got {len(arms)}.")
    features = _names(body.get("features", []), "features", MAX_FEATURES)
    strategy = _check_strategy(body["strategy"], features)
    kind = body.get("reward_kind", "clicks")
    if kind not in REWARD_KINDS:
        _refuse(f"reward_kind {kind!r} is not one of clicks, number.")
    low, high = (0.0, 1.0)
    if kind == "number":
        if "reward_range" not in body or not isinstance(body["reward_range"], list) or len(body["reward_range"]) != 2:
            _refuse("reward_kind number needs reward_range, [low, high].")
        low, high = (_finite(v, "reward_range", REWARD_LIMIT) for v in body["reward_range"])
        if not low < high:
            _refuse(f"reward_range [{low:g}, {high:g}] must have low below high.")
    from qlearn.bandits import strategies

    if not CONTEXTUAL.count(strategy.split(":")[0]) and strategies.parse(strategy).bernoulli_only \
            and not (0.0 <= low and high <= 1.0):
        _refuse(f"strategy {strategy} models click rates in [0, 1]; rewards in [{low:g}, {high:g}] need "
                f"thompson-gaussian, ucb or epsilon-greedy.")
    wait = _finite(body.get("reward_wait_seconds", DEFAULT_WAIT_SECONDS), "reward_wait_seconds")
    if not 0 < wait <= MAX_WAIT_SECONDS:
        _refuse(f"reward_wait_seconds must be above 0 and at most {MAX_WAIT_SECONDS:g} (366 days), got {wait:g}.")
    default = body.get("default_reward", 0.0 if kind == "clicks" else None)
    if default is not None:
        default = check_reward(_finite(default, "default_reward"), kind, (low, high))
    burn_in = body.get("burn_in", 0)
    if isinstance(burn_in, bool) or not isinstance(burn_in, int) or not 0 <= burn_in <= MAX_BURN_IN:
        _refuse(f"burn_in must be a whole number of rewards from 0 to {MAX_BURN_IN:,}, got {_short(burn_in)}.")
    mode = body.get("mode", "bandit")
    if mode not in MODES:
        _refuse(f"mode {mode!r} is not one of bandit, apprentice, ab.")
    baseline = body.get("baseline", arms[0])
    if baseline not in arms:
        _refuse(f"baseline {baseline!r} is not one of the arms ({', '.join(arms)}).")
    min_weight = _finite(body.get("min_weight", 0.0), "min_weight")
    if not 0.0 <= min_weight <= 1.0 / len(arms):
        _refuse(f"min_weight must lie in [0, 1/{len(arms)}] (each of {len(arms)} arms at least that share), "
                f"got {min_weight:g}.")
    if min_weight > 0 and mode != "bandit":
        _refuse(f"min_weight applies to mode bandit only; mode {mode} serves a fixed policy.")
    return ExperimentConfig(name=name, arms=arms, strategy=strategy, features=features, reward_kind=kind,
                            reward_range=(low, high), reward_wait_seconds=wait, default_reward=default,
                            burn_in=burn_in, mode=mode, baseline=baseline, min_weight=min_weight)


def check_reward(value: float, kind: str, reward_range: tuple[float, float]) -> float:
    """The reward if it fits the experiment's kind, else a 422 naming what is allowed."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _refuse(f"a reward must be a finite number, got {_short(value)}.")
    if kind == "clicks" and value not in (0.0, 1.0):
        _refuse(f"this experiment's rewards are clicks, 0 or 1; got {value:g}.")
    low, high = reward_range
    if not low <= value <= high:
        _refuse(f"this experiment's rewards lie in [{low:g}, {high:g}]; got {value:g}.")
    return float(value)


def context_vector(config: ExperimentConfig, context) -> list[float]:
    """The context's numbers in the config's feature order, or a 422 naming the missing or bad one."""
    context = context or {}
    if not isinstance(context, dict):
        _refuse("context must be an object of feature name to number.")
    missing = [f for f in config.features if f not in context]
    if missing:
        _refuse(f"the context lacks feature {missing[0]!r}; this experiment needs {', '.join(config.features)}.")
    extra = sorted(set(context) - set(config.features))
    if extra:
        allowed = ", ".join(config.features) or "none"
        _refuse(f"the context has feature {extra[0]!r}, which this experiment does not know (it knows {allowed}).")
    return [_finite(context[f], f"context feature {f!r}", CONTEXT_LIMIT) for f in config.features]
