"""Your own toy-text env, compiled: a Gymnasium env's `P` table as a native `TabularEnv`.

A Gymnasium env with Discrete observation and action spaces and a toy-text table
(`env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated), ...]`, the reset distribution
in `initial_state_distrib` when it has one) trains natively: the compiled loop, vmapped seeds,
and the optimum and exact evaluation of value iteration beside every result. Before the table is
trusted it is checked against the env's own `step` on sampled transitions (`check_table`); a table
that disagrees is named in one sentence and the env trains through the host loop instead.
"""

from __future__ import annotations

import dataclasses
import logging
import numbers

import numpy as np
from gymnasium import spaces

from qlearn.envs._checks import check_max_steps
from qlearn.envs.core import EnvSpec, TabularEnv, table_from_gymnasium_P
from qlearn.errors import QlearnError

logger = logging.getLogger("qlearn")

# Resets sampled to estimate the start distribution of an env without `initial_state_distrib`.
RESET_SAMPLES = 2_000
# Steps of the env's own `step` that the table is checked against (at most; every (s, a) at least once
# when the env can be put in any state).
CHECK_STEPS = 20_000
REWARD_TOLERANCE = 1e-5


def _outcomes(P, s: int, a: int, where: str) -> list[tuple[float, int, float, bool]]:
    """`P[s][a]` as checked (prob, next_state, reward, terminated) tuples."""
    try:
        outcomes = [tuple(outcome) for outcome in P[s][a]]
    except (KeyError, IndexError, TypeError):
        raise QlearnError(f"{where} has no P[{s}][{a}]; P[s][a] must list (prob, next_state, reward, terminated) "
                          "for every state s and action a.") from None
    if not outcomes or any(len(outcome) != 4 for outcome in outcomes):
        raise QlearnError(f"{where}'s P[{s}][{a}] = {P[s][a]!r} is not a non-empty list of "
                          "(prob, next_state, reward, terminated) tuples.")
    return outcomes


def check_P(P, n_states: int, n_actions: int, where: str = "the table") -> None:
    """A QlearnError, in one sentence, unless `P` is a complete toy-text table of this size."""
    if len(P) != n_states:
        raise QlearnError(f"{where} has {len(P)} states in P but {n_states} observations; P needs one entry per state.")
    for s in range(n_states):
        for a in range(n_actions):
            outcomes = _outcomes(P, s, a, where)
            probs = [prob for prob, *_ in outcomes]
            if any(not isinstance(p, numbers.Real) or not p >= 0 for p in probs) or abs(sum(probs) - 1) > 1e-4:
                raise QlearnError(f"{where}'s P[{s}][{a}] has probabilities {probs}, which do not sum to 1; each "
                                  "P[s][a] must be a distribution over its outcomes.")
            bad = [nxt for _, nxt, *_ in outcomes if not (isinstance(nxt, numbers.Integral) and 0 <= nxt < n_states)]
            if bad:
                raise QlearnError(f"{where}'s P[{s}][{a}] leads to state {bad[0]!r}, outside 0..{n_states - 1}.")


def _check_initial(initial, n_states: int, where: str) -> np.ndarray:
    initial = np.asarray(initial, np.float64).reshape(-1)
    if initial.shape != (n_states,) or not np.isfinite(initial).all() or (initial < 0).any() or abs(initial.sum() - 1) > 1e-4:
        raise QlearnError(f"{where}'s start distribution has shape {initial.shape} and sum {initial.sum():.4g}; give "
                          f"{n_states} non-negative probabilities that sum to 1.")
    return initial / initial.sum()


class OwnTableEnv(TabularEnv):
    """A native tabular env driven by a user's own table (`tabular_env`, `make` on a toy-text env)."""

    # Its id does not fix its table (the user's code may change it): cached values key on the table.
    fixed_by_id = False


def tabular_env(P, initial, max_steps: int | None = None, env_id: str = "TabularEnv", kwargs: dict | None = None) -> OwnTableEnv:
    """A native tabular env from a bare toy-text table.

    Args:
        P: `P[s][a] = [(prob, next_state, reward, terminated), ...]` for every state and action (a
            dict or a list, as Gymnasium's toy-text envs keep it).
        initial: [S] the start distribution.
        max_steps: truncate episodes after this many steps; None for no limit.
        env_id, kwargs: what the env's spec (and a run's record) calls it.

    An outcome counts as a success (the metrics' `success`) when it ends the episode with the best
    reward any ending in the table gives: FrozenLake's goal, not its holes.
    """
    where = f"tabular_env({env_id!r})"
    if not hasattr(P, "__len__") or len(P) == 0:
        raise QlearnError(f"{where} got P={type(P).__name__}; give P[s][a] = [(prob, next_state, reward, terminated), ...].")
    n_states, n_actions = len(P), len(_outcomes_row(P, where))
    check_P(P, n_states, n_actions, where)
    table = table_from_gymnasium_P(P, _check_initial(initial, n_states, where), success=_best_ending(P))
    spec = EnvSpec(env_id, n_actions, n_states, max_steps=check_max_steps(max_steps), kwargs=dict(kwargs or {}))
    return OwnTableEnv(spec, table)


def _best_ending(P):
    """The `success` rule of a user's table: an outcome that ends the episode with the best reward
    any ending gives (FrozenLake's goal, not its holes; the windy gridworld's goal). Self-loops of
    absorbing states are left out: an episode has ended before it could take one."""
    endings = [r for s in range(len(P)) for a in range(len(P[s])) for _, nxt, r, term in P[s][a] if term and nxt != s]
    best = max(endings, default=None)
    return lambda s, a, outcome: bool(outcome[3]) and outcome[1] != s and outcome[2] == best


def _outcomes_row(P, where: str):
    try:
        return P[0]
    except (KeyError, IndexError, TypeError):
        raise QlearnError(f"{where} has no P[0]; give P[s][a] for states 0 .. S-1.") from None


def has_table(gym_env) -> bool:
    """Whether a Gymnasium env is toy-text style: Discrete spaces and a `P` table."""
    inner = gym_env.unwrapped
    return (isinstance(gym_env.observation_space, spaces.Discrete) and isinstance(gym_env.action_space, spaces.Discrete)
            and getattr(inner, "P", None) is not None)


def start_distribution(gym_env, n_states: int, seed: int = 0) -> np.ndarray:
    """The env's `initial_state_distrib`, else the frequencies of `RESET_SAMPLES` seeded resets."""
    inner = gym_env.unwrapped
    given = getattr(inner, "initial_state_distrib", None)
    if given is not None:
        return np.asarray(given, np.float64)
    counts = np.zeros(n_states)
    for i in range(RESET_SAMPLES):
        counts[int(inner.reset(seed=seed + i)[0])] += 1
    return counts / counts.sum()


def _lists(outcomes, next_state: int, reward: float, terminated: bool) -> bool:
    return any(prob > 0 and nxt == next_state and abs(r - reward) <= REWARD_TOLERANCE and bool(t) == terminated
               for prob, nxt, r, t in outcomes)


def _absorbing(outcomes, s: int) -> bool:
    """Whether `P[s][a]` is a terminal state's self-loop (toy text's goal and holes)."""
    return all(bool(term) and nxt == s for _, nxt, _, term in outcomes)


def check_table(gym_env, P, initial: np.ndarray, seed: int = 0, steps: int = CHECK_STEPS) -> str | None:
    """None when `P` agrees with the env's own `step` on sampled transitions, else one sentence
    naming the first (state, action) where they differ.

    Every outcome `step` gives must be one `P[s][a]` lists (same next state, reward and
    termination) and every reset state must have start probability > 0. An env with a toy-text
    `s` attribute is put in each state in turn (every (s, a) is tried, but for the absorbing
    self-loops of terminal states, which no episode steps from); any other is walked from its
    resets with random actions.
    """
    inner = gym_env.unwrapped
    n_states, n_actions = int(gym_env.observation_space.n), int(gym_env.action_space.n)
    rng = np.random.default_rng(seed)
    placeable = isinstance(getattr(inner, "s", None), (numbers.Integral, np.integer))
    pairs = np.stack(np.divmod(np.arange(n_states * n_actions), n_actions), axis=1)
    repeats = max(1, steps // len(pairs))
    state = None
    for t in range(min(steps, repeats * len(pairs)) if placeable else steps):
        if placeable:
            s, a = (int(v) for v in pairs[t % len(pairs)])
            if _absorbing(P[s][a], s):
                continue
            inner.s = s
        else:
            if state is None:
                state = int(inner.reset(seed=seed + t)[0])
                if initial[state] <= 0:
                    return f"the env's reset gave state {state}, which the start distribution gives probability 0."
            s, a = state, int(rng.integers(n_actions))
        obs, reward, terminated, truncated, _ = inner.step(a)
        next_state = int(obs)
        if not _lists(P[s][a], next_state, float(reward), bool(terminated)):
            return (f"P[{s}][{a}] does not list what env.step({a}) gave from state {s} (next state {next_state}, "
                    f"reward {float(reward):g}, terminated {bool(terminated)}).")
        state = None if (terminated or truncated or rng.random() < 0.01) else next_state
    return None


def from_gymnasium(gym_env, env_id: str | None = None, kwargs: dict | None = None):
    """`gym_env` compiled to a native `TabularEnv` when its `P` table checks out, else `None`
    (after a one-sentence notice when the table is malformed or disagrees with the env's own `step`).

    Args:
        gym_env: a Gymnasium env with `has_table(gym_env)`.
        env_id, kwargs: the id (and options) that make it again (default: its registered id).
    """
    inner = gym_env.unwrapped
    n_states, n_actions = int(gym_env.observation_space.n), int(gym_env.action_space.n)
    registered = gym_env.spec
    env_id = env_id or (registered.id if registered is not None else type(inner).__name__)
    where = f"{env_id}'s table"
    try:
        check_P(inner.P, n_states, n_actions, where)
        initial = _check_initial(start_distribution(gym_env, n_states), n_states, where)
        mismatch = check_table(gym_env, inner.P, initial)
    except QlearnError as malformed:  # a `P` that is no toy-text table: the env itself may still be fine
        mismatch = str(malformed)
    if mismatch is not None:
        logger.warning("qlearn: %s trains through the host loop, not compiled from its P table: %s", env_id, mismatch)
        return None
    max_steps = registered.max_episode_steps if registered is not None else None
    env = tabular_env(inner.P, initial, max_steps, env_id=env_id,
                      kwargs=dict(registered.kwargs if kwargs is None and registered is not None else kwargs or {}))
    env.spec = dataclasses.replace(env.spec, reward_threshold=registered.reward_threshold if registered else None)
    return env
