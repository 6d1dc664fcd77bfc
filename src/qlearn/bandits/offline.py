"""Offline (off-policy) evaluation of ad-selection policies on a log of shown ads and clicks.

A log is a DataFrame with one row per impression: context (feature) columns, the shown ad
(`action`, 0 to A-1), the behaviour policy's probability of showing it (`propensity`) and the
click (`reward`). Four estimates of a policy's value (its expected reward per impression):

- `replay` (Li, Chu, Langford and Wang 2011): walk the log in order, keep the rounds where the
  evaluated policy picks the logged ad, average their rewards; a learning policy learns on the kept
  rounds only. Unbiased when the log's ads were chosen uniformly at random.
- `ips`: mean of w * reward, w = pi(logged ad | x) / propensity. Unbiased for any logging policy
  that gives every ad a positive probability.
- `snips`: self-normalised IPS, sum(w * reward) / sum(w); a little biased, much less variance.
- `dr` (doubly robust, Dudik, Langford and Li 2011): a reward model's prediction under pi plus the
  IPS-weighted residual of the logged ad; unbiased if either the propensities or the model are
  right. The model (per-ad ridge regression or per-ad mean) is cross-fitted on two folds.

Confidence intervals are normal (mean +- z * standard error over rounds; for SNIPS by the delta
method), and Wilson intervals for replay when rewards are clicks (0 or 1).

A policy is either a function `contexts [n, d] -> probabilities [n, A]` (a fixed policy) or a
`LearningPolicy`, whose `probs(state, x, t, key)` is asked round by round in log order and whose
`update(state, x, action, reward)` learns; `from_strategy` and `from_contextual` wrap the
strategies of `qlearn.bandits`. `t` is the policy's own clock: the number of updates so far.
By default (`learn="matched"`, the replay rule) every estimator runs the same learning pass, so
all four estimate the same thing: the mean reward of the policy over the rounds it learns along.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np
import pandas as pd
from scipy import stats

from qlearn.errors import QlearnError
from qlearn.limits import INT32_MAX, check_finite, check_fits, dense_table_bytes, pytree_bytes

ESTIMATORS = ("replay", "ips", "snips", "dr")
REWARD_MODELS = ("ridge", "mean")
IGNORED_COLUMNS = ("round", "timestamp", "decision_id", "time")  # the last two: `qlearn serve`'s log


# -- the log --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Log:
    """A validated log as arrays: contexts [n, d], actions [n] int, rewards [n], propensities [n]."""

    contexts: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    propensities: np.ndarray
    n_actions: int
    feature_names: list[str] = field(default_factory=list)

    @property
    def n_rounds(self) -> int:
        return int(self.actions.size)

    @property
    def binary_rewards(self) -> bool:
        return bool(np.all((self.rewards == 0) | (self.rewards == 1)))


def _check_one_hot_width(frame: pd.DataFrame, features: Sequence[str]) -> None:
    """Refuse text columns whose one-hot encoding (rows x distinct values) cannot fit, before encoding."""
    widths = {column: int(frame[column].nunique(dropna=False)) for column in features
              if not (pd.api.types.is_bool_dtype(frame[column]) or pd.api.types.is_numeric_dtype(frame[column]))}
    if not widths:
        return
    widest = max(widths, key=widths.get)
    width = len(features) + 1 + sum(widths.values())
    # get_dummies' table, its float copy and the concatenated context matrix
    check_fits(dense_table_bytes(len(frame), width, copies=3),
               f"one-hot encoding the log's text columns ({len(frame):,} rows x {width:,} columns; {widest!r} alone "
               f"has {widths[widest]:,} distinct values)",
               f"leave {widest!r} out with --features, or group its rare values into one")


def _context_matrix(frame: pd.DataFrame, features: Sequence[str]) -> tuple[np.ndarray, list[str]]:
    """Numeric columns as they are, text or categorical columns one-hot; a constant 1 column last."""
    _check_one_hot_width(frame, features)
    parts, names = [], []
    for column in features:
        values = frame[column]
        if pd.api.types.is_bool_dtype(values) or pd.api.types.is_numeric_dtype(values):
            numeric = values.to_numpy(dtype=np.float64)
            if not np.all(np.isfinite(numeric)):
                raise QlearnError(f"The feature column {column!r} has missing or infinite values; fill or drop them.")
            parts.append(numeric[:, None])
            names.append(column)
        else:
            dummies = pd.get_dummies(values.astype("string").fillna("<missing>"), prefix=column, prefix_sep="=")
            parts.append(dummies.to_numpy(dtype=np.float64))
            names.extend(dummies.columns)
    parts.append(np.ones((len(frame), 1)))
    names.append("bias")
    return np.concatenate(parts, axis=1), names


def validate_log(frame: pd.DataFrame, features: Optional[Sequence[str]] = None, n_actions: Optional[int] = None,
                 action: str = "action", reward: str = "reward", propensity: str = "propensity") -> Log:
    """Check a log and turn it into arrays, or say in one sentence what is wrong with it.

    `features` are the context columns (default: every column but the action, reward and
    propensity columns, `round` and `timestamp`); a `click` column stands in for a missing
    `reward`. Actions must be whole numbers 0 to n_actions - 1 (default: the largest plus one).
    """
    if not isinstance(frame, pd.DataFrame):
        raise QlearnError(f"A log must be a pandas DataFrame, got {type(frame).__name__}.")
    if reward not in frame.columns and reward == "reward" and "click" in frame.columns:
        reward = "click"
    if action not in frame.columns and action == "action" and "arm" in frame.columns:  # `qlearn serve`'s log
        action = "arm"
    for column in (action, propensity, reward):
        if column not in frame.columns:
            shown = ", ".join(map(str, frame.columns[:12])) + (", ..." if len(frame.columns) > 12 else "")
            raise QlearnError(f"The log has no {column!r} column (it has {shown or 'no columns'}); it needs "
                              f"{action!r}, {propensity!r} and {reward!r}.")
    if len(frame) == 0:
        raise QlearnError("The log is empty; it needs at least one logged impression.")
    if features is None:
        features = [c for c in frame.columns if c not in (action, reward, propensity, *IGNORED_COLUMNS)]
    missing = [c for c in features if c not in frame.columns]
    if missing:
        raise QlearnError(f"The log has no feature column {missing[0]!r}.")
    actions_raw = pd.to_numeric(frame[action], errors="coerce").to_numpy(dtype=np.float64)
    if not np.all(np.isfinite(actions_raw)) or np.any(actions_raw != np.round(actions_raw)) or actions_raw.min() < 0:
        raise QlearnError(f"The {action!r} column must hold whole numbers 0, 1, 2, ... (the shown ad's index).")
    if actions_raw.max() >= INT32_MAX:
        raise QlearnError(f"The {action!r} column holds ad {actions_raw.max():g}, beyond the largest ad index "
                          f"{INT32_MAX - 1:,}; number the ads 0, 1, 2, ... densely.")
    actions = actions_raw.astype(np.int64)
    count = int(actions.max()) + 1 if n_actions is None else int(n_actions)
    if actions.max() >= count:
        raise QlearnError(f"The log shows ad {int(actions.max())}, but there are only {count} ads (0 to {count - 1}).")
    check_log_memory(len(frame), count, action)
    propensities = pd.to_numeric(frame[propensity], errors="coerce").to_numpy(dtype=np.float64)
    bad = ~((propensities > 0) & (propensities <= 1))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise QlearnError(f"Propensities must lie in (0, 1], but row {row} has {propensities[row]:g}; an ad the logging "
                          f"policy could never show cannot be evaluated by importance weighting.")
    rewards = pd.to_numeric(frame[reward], errors="coerce").to_numpy(dtype=np.float64)
    if not np.all(np.isfinite(rewards)):
        row = int(np.flatnonzero(~np.isfinite(rewards))[0])
        raise QlearnError(f"The {reward!r} column must hold numbers (clicks 0 or 1), but row {row} does not.")
    contexts, names = _context_matrix(frame, list(features))
    return Log(contexts=contexts, actions=actions, rewards=rewards, propensities=propensities, n_actions=count,
               feature_names=names)


def check_log_memory(n_rounds: int, n_actions: int, action: str = "action") -> None:
    """Refuse a log whose [rounds, ads] tables cannot fit: the largest ad id sets the ad count, so
    one id near 10^9 makes every table 10^9 wide. The tables: the policy's probabilities (float32
    in the pass, float64 after), the reward model's predictions and their products (float64)."""
    check_fits(dense_table_bytes(n_rounds, n_actions, copies=5),
               f"evaluating a log of {n_rounds:,} rounds over {n_actions:,} ads (the largest {action!r} id plus one)",
               "renumber the ads densely 0 to A-1 (e.g. with pandas.factorize)")


def check_rewards(log: Log, policy: "Policy", name: str) -> None:
    """A policy that models click rates (a Beta posterior) needs rewards in [0, 1]: fed others, its
    posterior parameters fall below zero, where no Beta distribution exists."""
    low, high = float(log.rewards.min()), float(log.rewards.max())
    if getattr(policy, "bernoulli_only", False) and (low < 0 or high > 1):
        raise QlearnError(f"Policy {name!r} models click rates in [0, 1], but the log's rewards run from {low:g} to "
                          f"{high:g}; rescale them to [0, 1] (offline.rescale_rewards(log, {low:g}, {high:g})) or "
                          f"evaluate a strategy for any rewards, such as ucb or epsilon-greedy.")


def rescale_rewards(log: Log, low: float, high: float) -> Log:
    """The log with rewards mapped from the stated range [low, high] onto [0, 1] (a reward outside
    the range is refused: it would be outside [0, 1] after)."""
    low, high = check_finite(low, "the reward range's low end"), check_finite(high, "the reward range's high end")
    if not high > low:
        raise QlearnError(f"The reward range must have low < high, got [{low:g}, {high:g}].")
    if log.rewards.min() < low or log.rewards.max() > high:
        raise QlearnError(f"The log's rewards run from {log.rewards.min():g} to {log.rewards.max():g}, outside the "
                          f"stated range [{low:g}, {high:g}]; state a range that holds them all.")
    return dataclasses.replace(log, rewards=(log.rewards - low) / (high - low))


# -- policies -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LearningPolicy:
    """A policy that learns as it goes; pure JAX functions, run in one `lax.scan` over the log.

    init(n_actions, n_features) -> state; probs(state, x [d], t, key) -> [A] probabilities;
    update(state, x [d], action, reward) -> state.
    """

    init: Callable[[int, int], Any]
    probs: Callable[[Any, Any, Any, Any], Any]
    update: Callable[[Any, Any, Any, Any], Any]
    name: str = "learning policy"
    # True when the policy models click rates (a Beta posterior): rewards must lie in [0, 1].
    bernoulli_only: bool = False
    # False when probs depend on the state alone (not on x or t): the pass then recomputes them
    # only after an update, which makes Thompson's Monte Carlo probabilities affordable on a long log.
    probs_vary_each_round: bool = True


FixedPolicy = Callable[[np.ndarray], np.ndarray]
Policy = Union[LearningPolicy, FixedPolicy]


def from_strategy(strategy, name: str = "strategy") -> LearningPolicy:
    """A context-free bandit strategy (init(A), probs(state, t, key), update(state, a, r))."""
    return LearningPolicy(init=lambda n_actions, n_features: strategy.init(n_actions),
                          probs=lambda state, x, t, key: strategy.probs(state, t, key),
                          update=lambda state, x, action, reward: strategy.update(state, action, reward), name=name,
                          probs_vary_each_round=getattr(strategy, "probs_use_time", True),
                          bernoulli_only=getattr(strategy, "bernoulli_only", False))


def from_contextual(strategy, name: str = "contextual") -> LearningPolicy:
    """A contextual strategy (init(A, d), probs(state, x, t, key), update(state, x, a, r))."""
    return LearningPolicy(init=strategy.init, probs=strategy.probs, update=strategy.update, name=name,
                          bernoulli_only=getattr(strategy, "bernoulli_only", False))


def uniform(n_actions: int) -> FixedPolicy:
    """Every ad with probability 1 / n_actions."""
    return lambda contexts: np.full((len(contexts), n_actions), 1.0 / n_actions)


def always(action: int, n_actions: int) -> FixedPolicy:
    """Always the same ad."""
    return lambda contexts: np.eye(n_actions)[np.full(len(contexts), action)]


def _check_probabilities(probs: np.ndarray, log: Log, name: str) -> np.ndarray:
    probs = np.asarray(probs, dtype=np.float64)
    if probs.shape != (log.n_rounds, log.n_actions):
        raise QlearnError(f"Policy {name!r} gave probabilities of shape {probs.shape}; it must give one row of "
                          f"{log.n_actions} per logged round, {(log.n_rounds, log.n_actions)}.")
    sums = probs.sum(1)
    if not np.all(np.isfinite(probs)) or probs.min() < -1e-9 or np.abs(sums - 1).max() > 1e-3:
        raise QlearnError(f"Policy {name!r} must give non-negative probabilities that sum to 1 in every row.")
    return np.clip(probs, 0, None) / sums[:, None]


@dataclass(frozen=True)
class PolicyPass:
    """What a policy did along the log: probs [n, A] before each round, kept [n] replay matches."""

    probs: np.ndarray
    kept: np.ndarray


def _learning_pass(log: Log, policy: LearningPolicy, key, learn: str) -> PolicyPass:
    import jax
    import jax.numpy as jnp

    contexts = jnp.asarray(log.contexts, jnp.float32)
    actions = jnp.asarray(log.actions, jnp.int32)
    rewards = jnp.asarray(log.rewards, jnp.float32)
    n_actions = log.n_actions

    def fresh_probs(state, x, clock, key):
        probs = jnp.asarray(policy.probs(state, x, clock, key), jnp.float32)
        return jnp.clip(probs, 0, None) / jnp.sum(jnp.clip(probs, 0, None))

    def step(carry, inputs):
        state, clock, step_key, cached, stale = carry
        x, action, reward = inputs
        step_key, probs_key, pick_key = jax.random.split(step_key, 3)
        if policy.probs_vary_each_round:
            probs = fresh_probs(state, x, clock, probs_key)
        else:  # the state has not changed since the last update: neither have its probabilities
            probs = jax.lax.cond(stale, lambda: fresh_probs(state, x, clock, probs_key), lambda: cached)
        picked = jax.random.categorical(pick_key, jnp.log(probs))
        kept = picked == action
        learns = kept if learn == "matched" else jnp.bool_(True)
        learned = policy.update(state, x, action, reward)
        state = jax.tree_util.tree_map(lambda new, old: jnp.where(learns, new, old), learned, state)
        return (state, clock + learns.astype(jnp.int32), step_key, probs, learns), (probs, kept)

    @jax.jit
    def run(run_key):
        start = (policy.init(n_actions, log.contexts.shape[1]), jnp.int32(0), run_key,
                 jnp.zeros(n_actions, jnp.float32), jnp.bool_(True))
        return jax.lax.scan(step, start, (contexts, actions, rewards))[1]

    probs, kept = run(key)
    return PolicyPass(probs=np.asarray(probs, np.float64), kept=np.asarray(kept))


def run_policy(log: Log, policy: Policy, key, learn: str = "matched", name: str = "policy") -> PolicyPass:
    """The policy's probabilities on every logged round and which rounds replay keeps.

    learn="matched": a learning policy learns on the rounds where its pick equals the logged ad
    (the replay rule); "all": it learns from every logged round (an off-policy learner).
    """
    import jax

    if learn not in ("matched", "all"):
        raise QlearnError(f"learn {learn!r} is not one of matched, all.")
    if isinstance(policy, LearningPolicy):
        check_rewards(log, policy, name)
        state = jax.eval_shape(lambda: policy.init(log.n_actions, log.contexts.shape[1]))
        check_fits(pytree_bytes(state), f"the state of policy {name!r} ({log.n_actions:,} ads x "
                                        f"{log.contexts.shape[1]:,} context features)",
                   "use fewer context columns (--features) or fewer ads")
        return _learning_pass(log, policy, key, learn)
    if not callable(policy):
        raise QlearnError(f"Policy {name!r} is neither a function of the contexts nor a LearningPolicy.")
    probs = _check_probabilities(policy(log.contexts), log, name)
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel().tolist())
    picked = (probs.cumsum(1) < rng.random((log.n_rounds, 1))).sum(1).clip(0, log.n_actions - 1)
    return PolicyPass(probs=probs, kept=picked == log.actions)


# -- reward models --------------------------------------------------------------------------------
def _fit_predict(contexts, actions, rewards, train, n_actions, model: str, ridge: float) -> np.ndarray:
    """Predicted reward [n, A] of every ad for every row, from a model fitted on rows `train`."""
    overall = rewards[train].mean() if train.any() else 0.0
    predictions = np.full((len(contexts), n_actions), overall)
    for arm in np.unique(actions[train]):  # ads never shown keep the overall mean
        rows = train & (actions == arm)
        if not rows.any():
            continue
        if model == "mean":  # shrunk towards the overall mean by one pseudo-observation
            predictions[:, arm] = (rewards[rows].sum() + overall) / (rows.sum() + 1)
            continue
        x, y = contexts[rows], rewards[rows] - overall
        gram = x.T @ x + ridge * np.eye(x.shape[1])
        predictions[:, arm] = overall + contexts @ np.linalg.solve(gram, x.T @ y)
    return predictions


def reward_model(log: Log, model: str = "ridge", folds: int = 2, ridge: float = 1.0, seed: int = 0) -> np.ndarray:
    """Cross-fitted predictions [n, A]: each row predicted by a model fitted on the other folds."""
    if model not in REWARD_MODELS:
        raise QlearnError(f"reward model {model!r} is not one of {', '.join(REWARD_MODELS)}.")
    fold = np.random.default_rng(seed).integers(0, folds, log.n_rounds)
    predictions = np.empty((log.n_rounds, log.n_actions))
    for k in range(folds):
        held_out = fold == k
        if folds == 1:
            held_out[:] = True
        fitted = _fit_predict(log.contexts, log.actions, log.rewards, ~held_out if folds > 1 else held_out,
                              log.n_actions, model, ridge)
        predictions[held_out] = fitted[held_out]
    # A linear model can predict outside the rewards seen (a negative click rate); clip it back.
    return np.clip(predictions, log.rewards.min(), log.rewards.max())


# -- estimators -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate:
    """A policy value (expected reward per impression) with its confidence interval."""

    estimator: str
    value: float
    ci: tuple[float, float]
    std_error: float
    rounds_used: int

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "ci": list(self.ci), "std_error": self.std_error, "rounds_used": self.rounds_used}


def _normal(name: str, scores: np.ndarray, confidence: float, value: Optional[float] = None) -> Estimate:
    scores = np.asarray(scores, np.float64)
    if scores.size == 0:
        return Estimate(name, float("nan"), (float("nan"), float("nan")), float("nan"), 0)
    mean = float(scores.mean()) if value is None else value
    se = float(scores.std(ddof=1) / math.sqrt(scores.size)) if scores.size > 1 else float("nan")
    z = stats.norm.ppf(0.5 + confidence / 2)
    return Estimate(name, mean, (mean - z * se, mean + z * se), se, int(scores.size))


def replay_estimate(log: Log, run: PolicyPass, confidence: float = 0.95) -> Estimate:
    """Mean reward over the rounds where the policy picked the logged ad."""
    kept = log.rewards[run.kept]
    estimate = _normal("replay", kept, confidence)
    if kept.size and log.binary_rewards:
        from qlearn.bandits.abtest import wilson_interval

        low, high = wilson_interval([kept.sum()], [kept.size], 1 - confidence)
        estimate = Estimate("replay", estimate.value, (float(low[0]), float(high[0])), estimate.std_error, kept.size)
    return estimate


def _weights(log: Log, run: PolicyPass) -> np.ndarray:
    return run.probs[np.arange(log.n_rounds), log.actions] / log.propensities


def ips_estimate(log: Log, run: PolicyPass, confidence: float = 0.95) -> Estimate:
    return _normal("ips", _weights(log, run) * log.rewards, confidence)


def snips_estimate(log: Log, run: PolicyPass, confidence: float = 0.95) -> Estimate:
    weights = _weights(log, run)
    if weights.sum() <= 0:
        return Estimate("snips", float("nan"), (float("nan"), float("nan")), float("nan"), log.n_rounds)
    value = float((weights * log.rewards).sum() / weights.sum())
    influence = weights * (log.rewards - value) / weights.mean()  # delta method
    return _normal("snips", influence + value, confidence, value=value)


def dr_estimate(log: Log, run: PolicyPass, predictions: np.ndarray, confidence: float = 0.95) -> Estimate:
    rows = np.arange(log.n_rounds)
    direct = (run.probs * predictions).sum(1)
    residual = log.rewards - predictions[rows, log.actions]
    return _normal("dr", direct + _weights(log, run) * residual, confidence)


def logged_value(log: Log, confidence: float = 0.95) -> Estimate:
    """The logging policy's own mean reward (its click rate), with a normal interval."""
    return _normal("logged", log.rewards, confidence)


def estimate(log: Log | pd.DataFrame, policy: Policy, key=None, estimators: Sequence[str] = ESTIMATORS,
             model: str = "ridge", learn: str = "matched", confidence: float = 0.95, name: str = "policy",
             predictions: Optional[np.ndarray] = None) -> dict[str, Estimate]:
    """{estimator: Estimate} of one policy's value on the log (a DataFrame is validated first)."""
    import jax

    if isinstance(log, pd.DataFrame):
        log = validate_log(log)
    unknown = [e for e in estimators if e not in ESTIMATORS]
    if unknown:
        raise QlearnError(f"estimator {unknown[0]!r} is not one of {', '.join(ESTIMATORS)}.")
    if not 0 < confidence < 1:
        raise QlearnError(f"confidence must lie strictly between 0 and 1, got {confidence:g}.")
    run = run_policy(log, policy, jax.random.key(0) if key is None else key, learn=learn, name=name)
    results = {}
    for estimator in estimators:
        if estimator == "replay":
            results[estimator] = replay_estimate(log, run, confidence)
        elif estimator == "ips":
            results[estimator] = ips_estimate(log, run, confidence)
        elif estimator == "snips":
            results[estimator] = snips_estimate(log, run, confidence)
        else:
            if predictions is None:
                predictions = reward_model(log, model)
            results[estimator] = dr_estimate(log, run, predictions, confidence)
    return results


def evaluate(log: Log | pd.DataFrame, policies: Mapping[str, Policy], key=None, estimators: Sequence[str] = ESTIMATORS,
             model: str = "ridge", learn: str = "matched", confidence: float = 0.95) -> dict[str, Any]:
    """Every policy under every estimator, beside the logged policy's own click rate.

    Returns {"rounds", "n_actions", "logged": Estimate, "uniform_log": bool, "policies":
    {name: {estimator: Estimate}}}. Replay is unbiased only on a uniformly random log
    (`uniform_log`); on others read IPS, SNIPS and DR.
    """
    import jax

    if isinstance(log, pd.DataFrame):
        log = validate_log(log)
    key = jax.random.key(0) if key is None else key
    predictions = reward_model(log, model) if "dr" in estimators else None
    keys = jax.random.split(key, max(len(policies), 1))
    results = {name: estimate(log, policy, policy_key, estimators, model, learn, confidence, name, predictions)
               for (name, policy), policy_key in zip(policies.items(), keys)}
    uniform_log = bool(np.allclose(log.propensities, 1.0 / log.n_actions, rtol=1e-3))
    return {"rounds": log.n_rounds, "n_actions": log.n_actions, "logged": logged_value(log, confidence),
            "uniform_log": uniform_log, "policies": results}
