"""Ground truth for tabular environments: value iteration, exact policy evaluation, the optimum.

Everything here is a pure function of a `TransitionTable`, computed once per result (not per
step), so it is written for exactness rather than speed: numpy float64, exact linear solves and
exact backward induction. The table's float32 probabilities are renormalised in float64, so
FrozenLake's 1/3 slips are 1/3 to the last bit.

Conventions shared by every function:

- A `terminated` outcome ends the episode in its next state: nothing after it is counted and it
  is never bootstrapped (DESIGN 2.5). A time limit truncates; it is not a terminal state.
- Returns, lengths and success rates are undiscounted and taken from the reset distribution
  `table.initial`; `gamma` only shapes which policy value iteration finds.
- `max_steps=None` means no time limit (the infinite-horizon values).
- A policy is either deterministic, [S] ints, or stochastic, [S, A] action probabilities.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from qlearn.cache import values as cached_values
from qlearn.envs.core import NO_TIME_LIMIT, TransitionTable
from qlearn.errors import QlearnError

# The longest time limit evaluated step by step; beyond it use max_steps=None.
MAX_FINITE_HORIZON = 10_000_000
# Actions whose Q value is within this of the best count as tied in `solve` (see greedy_policy).
TIE_TOLERANCE = 1e-9
# How often value iteration tries to finish early by evaluating its greedy policy exactly.
_EXACT_CHECK_EVERY = 20


@dataclasses.dataclass(frozen=True)
class _Model:
    """A TransitionTable as float64 numpy arrays, probabilities renormalised."""

    probs: np.ndarray  # [S, A, K]
    next_state: np.ndarray  # [S, A, K] int
    reward: np.ndarray  # [S, A, K]
    terminated: np.ndarray  # [S, A, K] bool
    success: np.ndarray  # [S, A, K] bool
    initial: np.ndarray  # [S]

    @property
    def n_states(self) -> int:
        return self.probs.shape[0]

    @property
    def n_actions(self) -> int:
        return self.probs.shape[1]


def _model(table: TransitionTable) -> _Model:
    """Float64 copy of `table`, each outcome row and the reset distribution summing to 1."""
    probs = np.asarray(table.probs, np.float64)
    initial = np.asarray(table.initial, np.float64)
    return _Model(
        probs=probs / probs.sum(axis=-1, keepdims=True),
        next_state=np.asarray(table.next_state, np.int64),
        reward=np.asarray(table.reward, np.float64),
        terminated=np.asarray(table.terminated, bool),
        success=np.asarray(table.success, bool),
        initial=initial / initial.sum(),
    )


def _backup(model: _Model, v: np.ndarray, gamma: float) -> np.ndarray:
    """One Bellman backup: q[s, a] = E[r + gamma * v(s') * (not terminated)], shape [S, A]."""
    continuation = np.where(model.terminated, 0.0, v[model.next_state])
    return (model.probs * (model.reward + gamma * continuation)).sum(axis=-1)


# -- checks ----------------------------------------------------------------------------------
def _check_gamma(gamma: float) -> float:
    if not (isinstance(gamma, (int, float, np.floating)) and 0.0 < gamma <= 1.0):
        raise QlearnError(
            f"gamma={gamma!r} is not allowed; the discount must be in (0, 1], for example 0.99."
        )
    return float(gamma)


def _check_max_steps(max_steps) -> int | None:
    """None (no limit) or a positive int; NO_TIME_LIMIT and above count as no limit."""
    if max_steps is None:
        return None
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise QlearnError(
            f"max_steps={max_steps!r} is not allowed; give a positive number of steps or None "
            "for no time limit."
        )
    if max_steps >= NO_TIME_LIMIT:
        return None
    if max_steps > MAX_FINITE_HORIZON:
        raise QlearnError(
            f"max_steps={max_steps} is longer than the {MAX_FINITE_HORIZON:,} steps exact "
            "finite-horizon evaluation iterates; pass max_steps=None for the no-limit values."
        )
    return int(max_steps)


def _policy_matrix(policy, n_states: int, n_actions: int) -> np.ndarray:
    """[S, A] action probabilities from a deterministic [S] or stochastic [S, A] policy."""
    policy = np.asarray(policy)
    if policy.shape == (n_states,) and np.issubdtype(policy.dtype, np.integer):
        if policy.min() < 0 or policy.max() >= n_actions:
            raise QlearnError(
                f"the policy picks actions {policy.min()}..{policy.max()}, but this MDP has "
                f"actions 0..{n_actions - 1}; pass the greedy actions of a Q-table of this env."
            )
        return np.eye(n_actions)[policy]
    if policy.shape == (n_states, n_actions):
        matrix = policy.astype(np.float64)
        sums = matrix.sum(axis=1)
        if np.any(matrix < 0) or not np.allclose(sums, 1.0, atol=1e-6):
            raise QlearnError(
                "the stochastic policy has rows that are not probability distributions; each row "
                "of an [S, A] policy must be non-negative and sum to 1 (np.full((S, A), 1 / A) "
                "is the uniform random policy)."
            )
        return matrix / sums[:, None]
    raise QlearnError(
        f"a policy of shape {policy.shape} and dtype {policy.dtype} is not allowed; give [S]="
        f"[{n_states}] integer actions or [S, A]=[{n_states}, {n_actions}] action probabilities."
    )


# -- value iteration -------------------------------------------------------------------------
def greedy_policy(q, atol: float = 0.0) -> np.ndarray:
    """The greedy actions of a Q-table, [S, A] -> [S] int64.

    Ties go to the first (lowest) action index, as `np.argmax` does: an action counts as tied with
    the best when its value is within `atol` of it. `atol=0` means exact float ties only; a tiny
    `atol` makes the choice independent of rounding noise between actions that are equal in exact
    arithmetic (`solve` uses `TIE_TOLERANCE`).
    """
    q = np.asarray(q, np.float64)
    if q.ndim != 2:
        raise QlearnError(f"a Q-table of shape {q.shape} is not allowed; greedy_policy needs [S, A].")
    best = q.max(axis=1, keepdims=True)
    return np.argmax(q >= best - atol, axis=1).astype(np.int64)


def progressing_greedy_policy(table: TransitionTable, q, atol: float = TIE_TOLERANCE) -> np.ndarray:
    """Among the greedy actions of `q` [S, A], those that end the episode soonest: [S] int64.

    At gamma=1 many actions can tie: on FrozenLake 8x8 every safe state is worth 1 (the goal is
    reached with probability 1 eventually), so walking into a wall ties with the best move and
    the first-index greedy policy can wait forever and score 0. Restricted to the greedy actions
    (within `atol` of the best), this finds the policy of least expected episode length:

    1. a proper start, by levels (the attractor construction of probabilistic model checking):
       a greedy action that can end the episode, else one that can reach a lower level;
    2. policy iteration on the expected steps to the end, which from a proper start stays proper
       and converges to the quickest one (Bertsekas's stochastic shortest path).

    Every state with a level then ends its episode with probability 1 or reaches a state without
    one, so the policy attains the values `q` is greedy for. States without a level (no greedy
    action ever ends an episode) keep the first greedy action.
    """
    model = _model(table)
    q = np.asarray(q, np.float64)
    greedy = q >= q.max(axis=1, keepdims=True) - atol  # [S, A]
    policy, level = _proper_start(model, greedy, greedy_policy(q, atol))
    ending = np.isfinite(level)
    for _ in range(model.n_states + 1):  # policy iteration ends within a few sweeps; this bounds it
        steps = _expected_steps(model, policy, ending)
        # expected steps of each action: 1 + the steps of the states it goes on to (inf: none)
        after = np.where(model.terminated, 0.0, steps[model.next_state])
        action_steps = 1.0 + np.where(model.probs > 0, model.probs * after, 0.0).sum(axis=-1)
        action_steps = np.where(greedy, action_steps, np.inf)
        current = np.take_along_axis(action_steps, policy[:, None], axis=1)[:, 0]
        better = ending & (action_steps.min(axis=1) < current - 1e-9 * np.maximum(current, 1.0))
        if not better.any():
            break
        policy[better] = np.argmin(action_steps[better], axis=1)
    return policy


def _proper_start(model: _Model, greedy: np.ndarray, policy: np.ndarray):
    """(policy [S], level [S]): a greedy action per state that ends the episode or descends a level."""
    possible = model.probs > 0  # [S, A, K]
    level = np.full(model.n_states, np.inf)
    for k in range(1, model.n_states + 1):
        ends_or_descends = possible & (model.terminated | (level[model.next_state] < k))
        progress = greedy & ends_or_descends.any(axis=-1) & ~np.isfinite(level)[:, None]  # [S, A]
        fresh = progress.any(axis=1)
        if not fresh.any():
            break
        policy[fresh] = np.argmax(progress[fresh], axis=1)
        level[fresh] = k
    return policy, level


def _expected_steps(model: _Model, policy: np.ndarray, ending: np.ndarray) -> np.ndarray:
    """[S] expected steps to the end of the episode under a deterministic `policy`: a linear
    solve over the `ending` states (inf elsewhere, and where the policy leaves them)."""
    chain = _chain(model, np.eye(model.n_actions)[policy])
    inside = np.flatnonzero(ending)
    steps = np.full(model.n_states, np.inf)
    block = chain.continuation[np.ix_(inside, inside)]
    leaks = chain.continuation[inside].sum(axis=1) - block.sum(axis=1) > 1e-12
    with np.errstate(all="ignore"):
        solved = np.linalg.lstsq(np.eye(inside.size) - block, np.ones(inside.size), rcond=None)[0]
    steps[inside] = np.where(leaks | (solved < 0), np.inf, solved)
    return steps


def value_iteration(
    table: TransitionTable, gamma: float = 0.99, tol: float = 1e-10, max_iters: int = 100_000
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal action values of the discounted MDP: `(q [S, A], v [S])`, float64.

    Iterates `v <- max_a E[r + gamma * v(s')]` from `v = 0`, with terminated outcomes not
    bootstrapped, until the Bellman residual `max |T v - v|` is at most `tol`. Every few sweeps it
    evaluates the current greedy policy exactly (a linear solve); when that value already passes
    the residual test it is returned, so the answer is usually exact to rounding rather than to
    `tol * gamma / (1 - gamma)`.

    `gamma=1` is the undiscounted (stochastic shortest path) problem. It converges when every
    policy either ends the episode with probability 1 or, if it can cycle forever, pays for it
    (an endless Taxi or CliffWalking walk costs -1 a step), or when all rewards are non-negative
    (FrozenLake: the optimum is the best success probability). If some policy can collect reward
    forever the values grow without limit and this raises after `max_iters` sweeps. Beware that
    at gamma=1 the values need not single out a good policy: on FrozenLake 8x8 every safe state is
    worth 1 (the goal is reached with probability 1 eventually), so "walk into the wall" ties with
    the best move, and `greedy_policy` of these values can wait forever and score 0. Take policies
    from gamma < 1.

    Raises:
        QlearnError: gamma outside (0, 1], or no convergence within `max_iters` sweeps.
    """
    gamma = _check_gamma(gamma)
    if not tol > 0:
        raise QlearnError(f"tol={tol!r} is not allowed; the tolerance must be positive, e.g. 1e-10.")
    model = _model(table)
    v = np.zeros(model.n_states)
    for sweep in range(1, max_iters + 1):
        q = _backup(model, v, gamma)
        v_next = q.max(axis=1)
        residual = np.max(np.abs(v_next - v))
        v = v_next
        if residual <= tol or sweep % _EXACT_CHECK_EVERY == 0:
            exact = _exact_greedy_values(model, q, gamma, tol)
            if exact is not None:
                return exact, exact.max(axis=1)
            if residual <= tol:
                return q, v
    hint = (
        "with gamma=1 some policy may never end the episode while its return keeps changing, "
        "so use gamma < 1 or a time limit (horizon_optimum(table, max_steps))"
        if gamma == 1.0
        else "raise max_iters or tol"
    )
    raise QlearnError(
        f"value iteration did not converge to tol={tol:g} in max_iters={max_iters} sweeps "
        f"(gamma={gamma}); {hint}."
    )


def _exact_greedy_values(model: _Model, q: np.ndarray, gamma: float, tol: float):
    """Q of the greedy policy of `q`, evaluated exactly, if it is optimal to `tol`; else None."""
    policy = _policy_matrix(greedy_policy(q), model.n_states, model.n_actions)
    if gamma < 1.0:
        chain = _chain(model, policy)
        v = np.linalg.solve(np.eye(model.n_states) - gamma * chain.continuation, chain.reward)
    else:
        v = _undiscounted_values(model, policy).returns
        if not np.all(np.isfinite(v)):
            return None
    q_exact = _backup(model, v, gamma)
    return q_exact if np.max(np.abs(q_exact.max(axis=1) - v)) <= tol else None


# -- policy evaluation -----------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class PolicyValue:
    """Exact undiscounted performance of a policy from the reset distribution.

    Attributes:
        mean_return: expected episode return (undiscounted).
        mean_length: expected episode length in steps (truncation counts as the end).
        success_rate: probability that the episode ends with a `success` transition.
        max_steps: the time limit evaluated under, or None for none.
    """

    mean_return: float
    mean_length: float
    success_rate: float
    max_steps: int | None


@dataclasses.dataclass(frozen=True)
class _Chain:
    """The Markov chain of a policy: continuation [S, S] and per-step expectations [S]."""

    continuation: np.ndarray  # P(s -> s' and the episode goes on)
    reward: np.ndarray  # E[r | s]
    success: np.ndarray  # P(this step ends the episode with success | s)
    terminates: np.ndarray  # bool: some outcome with positive probability terminates


def _chain(model: _Model, policy: np.ndarray) -> _Chain:
    """The chain that `policy` ([S, A] probabilities) induces on the states of `model`."""
    n = model.n_states
    weight = policy[:, :, None] * model.probs  # [S, A, K]
    going_on = np.where(model.terminated, 0.0, weight)
    rows = np.broadcast_to(np.arange(n)[:, None, None], weight.shape)
    continuation = np.zeros((n, n))
    np.add.at(continuation, (rows.ravel(), model.next_state.ravel()), going_on.ravel())
    return _Chain(
        continuation=continuation,
        reward=(weight * model.reward).sum(axis=(1, 2)),
        success=(weight * model.success).sum(axis=(1, 2)),
        terminates=((weight > 0) & model.terminated).any(axis=(1, 2)),
    )


def evaluate_policy(table: TransitionTable, policy, max_steps: int | None = None) -> PolicyValue:
    """Exact expected return, length and success rate of `policy` from `table.initial`.

    With a time limit, backward induction over the steps left, t = 1..max_steps (exact). With
    `max_steps=None`, the infinite-horizon values of the absorbing chain, from a linear solve.

    A policy that, with positive probability, never ends the episode (it walks into a wall
    forever, or a closed loop of states with no way out) gets `mean_length = inf`; its
    `success_rate` stays exact, and its `mean_return` is: finite and exact when every reward in
    the endless loops is 0 (FrozenLake), `-inf` when they only cost (CliffWalking's -1 a step),
    `+inf` when they only pay, and `nan` when the endless sum has no limit (mixed signs).

    Args:
        policy: [S] int actions, or [S, A] action probabilities
            (`np.full((S, A), 1 / A)` is the uniform random policy).
        max_steps: the time limit in steps, or None for none.
    """
    model = _model(table)
    policy = _policy_matrix(policy, model.n_states, model.n_actions)
    max_steps = _check_max_steps(max_steps)
    if max_steps is None:
        per_state = _undiscounted_values(model, policy)
        returns, lengths, success = per_state.returns, per_state.lengths, per_state.success
    else:
        returns, lengths, success = _finite_horizon_values(model, policy, max_steps)
    support = model.initial > 0
    weights = model.initial[support]
    return PolicyValue(
        mean_return=float(np.sum(weights * returns[support])),
        mean_length=float(np.sum(weights * lengths[support])),
        # Clipped: a linear solve can land a rounding error above 1.
        success_rate=float(np.clip(np.sum(weights * success[support]), 0.0, 1.0)),
        max_steps=max_steps,
    )


def _finite_horizon_values(model: _Model, policy: np.ndarray, max_steps: int):
    """Per-state (return, length, success) [S] with `max_steps` steps left, by backward induction."""
    chain = _chain(model, policy)
    continuation = scipy.sparse.csr_matrix(chain.continuation)
    per_step = np.stack([chain.reward, np.ones(model.n_states), chain.success], axis=1)
    values = np.zeros_like(per_step)
    for _ in range(max_steps):
        updated = per_step + continuation @ values
        if np.array_equal(updated, values):  # every later step adds exactly nothing
            break
        values = updated
    return values[:, 0], values[:, 1], values[:, 2]


@dataclasses.dataclass(frozen=True)
class _StateValues:
    returns: np.ndarray
    lengths: np.ndarray
    success: np.ndarray


def _undiscounted_values(model: _Model, policy: np.ndarray) -> _StateValues:
    """Per-state infinite-horizon (return, length, success) of `policy` (see evaluate_policy).

    The chain splits into closed classes (strongly connected sets of states that neither
    terminate nor lead out: once in, the episode never ends) and the transient rest, from which
    the episode ends or enters a closed class with probability 1, so `I - P` restricted to the
    transient states is invertible.
    """
    chain = _chain(model, policy)
    n = model.n_states
    graph = scipy.sparse.csr_matrix(chain.continuation > 0)
    n_classes, label = scipy.sparse.csgraph.connected_components(
        graph, directed=True, connection="strong"
    )
    src, dst = graph.nonzero()
    leaves = np.zeros(n_classes, bool)
    np.logical_or.at(leaves, label[src], label[src] != label[dst])
    np.logical_or.at(leaves, label, chain.terminates)
    closed = ~leaves[label]  # [S] in a closed class

    transient = ~closed
    per_step = np.stack([chain.reward, np.ones(n), chain.success], axis=1)
    values = np.zeros((n, 3))
    block = chain.continuation[np.ix_(transient, transient)]
    values[transient] = np.linalg.solve(np.eye(transient.sum()) - block, per_step[transient])

    returns = values[:, 0].copy()
    lengths = np.where(_reaching(graph, closed), np.inf, values[:, 1])
    lengths[closed] = np.inf
    returns[closed] = 0.0
    endless = {kind: np.zeros(n, bool) for kind in ("up", "down", "undefined")}
    for c in np.unique(label[closed]):
        members = label == c
        total = _endless_sum(model, policy, chain, members)
        if total != 0.0:
            kind = "undefined" if math.isnan(total) else ("up" if total > 0 else "down")
            endless[kind] |= members
    up, down, undefined = (_reaching(graph, endless[k]) for k in ("up", "down", "undefined"))
    returns[up] = np.inf
    returns[down] = -np.inf
    returns[undefined | (up & down)] = np.nan
    values[closed, 2] = 0.0
    return _StateValues(returns=returns, lengths=lengths, success=values[:, 2])


def _endless_sum(model: _Model, policy: np.ndarray, chain: _Chain, members: np.ndarray) -> float:
    """The limit of the return summed forever inside one closed class: 0, inf, -inf or nan."""
    weight = policy[members][:, :, None] * model.probs[members]
    rewards = model.reward[members][weight > 0]
    if np.all(rewards == 0):
        return 0.0
    if np.all(rewards >= 0):  # irreducible: every transition recurs, so the gain is > 0
        return np.inf
    if np.all(rewards <= 0):
        return -np.inf
    # Mixed signs: the sign of the gain (mean reward per step under the stationary distribution).
    block = chain.continuation[np.ix_(members, members)]
    size = block.shape[0]
    system = np.vstack([block.T - np.eye(size), np.ones((1, size))])
    stationary = np.linalg.lstsq(system, np.r_[np.zeros(size), 1.0], rcond=None)[0]
    gain = stationary @ chain.reward[members]
    return np.nan if abs(gain) < 1e-12 else math.copysign(np.inf, gain)


def _reaching(graph, targets: np.ndarray) -> np.ndarray:
    """[S] bool: states with a path (of positive probability) to any of `targets`."""
    n = graph.shape[0]
    if not targets.any():
        return np.zeros(n, bool)
    # Search backwards from a virtual node (index n) that points at every target.
    virtual_row = scipy.sparse.csr_matrix(targets[None].astype(np.int8))
    edges = scipy.sparse.vstack([graph.T.astype(np.int8), virtual_row])
    edges = scipy.sparse.hstack([edges, scipy.sparse.csr_matrix((n + 1, 1), dtype=np.int8)])
    order = scipy.sparse.csgraph.breadth_first_order(
        edges.tocsr(), n, directed=True, return_predecessors=False
    )
    reached = np.zeros(n + 1, bool)
    reached[order] = True
    return reached[:n]


# -- the optimum -----------------------------------------------------------------------------
def horizon_optimum(table: TransitionTable, max_steps: int | None) -> float:
    """The best expected undiscounted return from `table.initial` within `max_steps` steps.

    Backward induction over the steps left, so it is the optimum over every policy, including
    ones that depend on the time step (near the limit it can pay to gamble). With
    `max_steps=None` it is the undiscounted infinite-horizon optimum, `value_iteration` with
    gamma=1 (a stochastic shortest path problem; see its assumptions).
    """
    model = _model(table)
    max_steps = _check_max_steps(max_steps)
    if max_steps is None:
        _, v = value_iteration(table, gamma=1.0)
    else:
        v = np.zeros(model.n_states)
        for _ in range(max_steps):
            updated = _backup(model, v, 1.0).max(axis=1)
            if np.array_equal(updated, v):
                break
            v = updated
    support = model.initial > 0
    return float(np.sum(model.initial[support] * v[support]))


# -- results ---------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Solution:
    """The ground truth for one tabular env: optimal values, the greedy policy and baselines.

    All returns are undiscounted expectations from the reset distribution under the env's time
    limit `max_steps` (None: no limit), computed exactly.

    Attributes:
        q: [S, A] optimal discounted action values (value iteration at `gamma`).
        v: [S] optimal discounted state values, `q.max(axis=1)`.
        policy: [S] the greedy policy of `q` (ties to the first action, see `greedy_policy`).
        gamma: the discount value iteration used.
        mean_return, mean_length, success_rate: the greedy policy's performance.
        horizon_optimum: the best return any policy can reach within `max_steps`.
        random_return, random_length, random_success_rate: the uniform random policy's.
        max_steps: the time limit, or None.
        env_id: the env's id, or None.
    """

    q: np.ndarray
    v: np.ndarray
    policy: np.ndarray
    gamma: float
    mean_return: float
    mean_length: float
    success_rate: float
    horizon_optimum: float
    random_return: float
    random_length: float
    random_success_rate: float
    max_steps: int | None
    env_id: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The scalars, JSON-friendly: infinite or undefined values become "inf", "-inf", "nan"."""
        out = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, np.ndarray):
                continue
            if isinstance(value, float) and not math.isfinite(value):
                value = str(value)
            out[field.name] = value
        return out


def solve(
    table: TransitionTable, max_steps: int | None, gamma: float = 0.99, env_id: str | None = None
) -> Solution:
    """Value iteration at `gamma`, then exact evaluation of the greedy and random policies."""
    gamma = _check_gamma(gamma)
    max_steps = _check_max_steps(max_steps)
    q, v = value_iteration(table, gamma)
    # Below gamma=1 discounting already prefers the quickest of tied routes; at 1 it cannot.
    policy = progressing_greedy_policy(table, q) if gamma == 1.0 else greedy_policy(q, atol=TIE_TOLERANCE)
    greedy = evaluate_policy(table, policy, max_steps)
    n_states, n_actions = q.shape
    random = evaluate_policy(table, np.full((n_states, n_actions), 1.0 / n_actions), max_steps)
    return Solution(
        q=q,
        v=v,
        policy=policy,
        gamma=gamma,
        mean_return=greedy.mean_return,
        mean_length=greedy.mean_length,
        success_rate=greedy.success_rate,
        horizon_optimum=horizon_optimum(table, max_steps),
        random_return=random.mean_return,
        random_length=random.mean_length,
        random_success_rate=random.success_rate,
        max_steps=max_steps,
        env_id=env_id,
    )


def _check_exact_table(env) -> None:
    """Raise unless `env` is a native tabular env whose transition table is exact."""
    spec = getattr(env, "spec", None)
    env_id = getattr(spec, "id", None)
    has_table = callable(getattr(env, "transition_table", None))
    if not (has_table and getattr(spec, "is_tabular", False)):
        raise QlearnError(
            f"{env_id or type(env).__name__!r} has no transition table; value iteration needs a "
            "tabular native env such as Taxi, FrozenLake or CliffWalking made with qlearn.make."
        )
    if getattr(env, "table_is_exact", True) is False:
        raise QlearnError(
            f"{env_id!r} changes its dynamics in a way its transition table does not hold (Taxi's "
            "fickle passenger), so its optimum would be wrong; make it without that option."
        )


def optimal(env_or_id, gamma: float = 0.99, **env_kwargs) -> Solution:
    """The `Solution` of a native tabular env, given as an env object or an id for `make`.

    Raises:
        QlearnError: gamma outside (0, 1]; an env without a transition table (a Gymnasium or
            continuous env); an env whose table is not exact (Taxi's fickle passenger).
    """
    gamma = _check_gamma(gamma)
    if isinstance(env_or_id, str):
        from qlearn.envs import make  # envs sit beside mdp; imported late to keep mdp standalone

        env = make(env_or_id, **env_kwargs)
    elif env_kwargs:
        raise QlearnError(
            f"env keyword arguments {sorted(env_kwargs)} were given with an env object; pass them "
            "with an env id instead, as optimal('Taxi-v3', ...)."
        )
    else:
        env = env_or_id
    _check_exact_table(env)
    spec = env.spec
    env_id = spec.id
    # An id fixes a built-in env's table; a user's own table (`module:Id`) may change between sessions.
    fixed_by_id = isinstance(env_or_id, str) and getattr(env, "fixed_by_id", True)
    key = {**_env_key(env, with_table=not fixed_by_id), "gamma": gamma}
    shapes = {"q": (spec.n_states, spec.n_actions), "v": (spec.n_states,), "policy": (spec.n_states,)}
    solution = cached_values.load_record("optimum", key, Solution, shapes)
    if solution is None:
        solution = solve(env.transition_table(), spec.max_steps, gamma, env_id=env_id)
        cached_values.save_record("optimum", key, solution)
    return solution


def random_policy_value(env) -> PolicyValue:
    """The uniform random policy's exact `PolicyValue` on a native tabular env (cached on disk).

    The same numbers as `evaluate_policy(env.transition_table(), np.full((S, A), 1 / A),
    env.spec.max_steps)`, computed once per env and then read from the value cache.
    """
    _check_exact_table(env)
    key = _env_key(env, with_table=True)
    value = cached_values.load_record("random", key, PolicyValue)
    if value is None:
        table = env.transition_table()
        uniform = np.full((table.n_states, table.n_actions), 1.0 / table.n_actions)
        value = evaluate_policy(table, uniform, env.spec.max_steps)
        cached_values.save_record("random", key, value)
    return value


# -- the value cache -------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    """Digest of the code that decides an env's table and its values (this file, envs/): an edit
    to it makes new keys, so a development checkout never reads what its old code computed."""
    root = Path(__file__).parent
    return cached_values.digest_files([root / "mdp.py", *sorted(root.glob("envs/*.py"))])


def _env_key(env, with_table: bool) -> dict[str, Any]:
    """What decides an env's values: its class, id, options and time limit, and the code.

    An env made from an id by `make` is fixed by these alone. An env object may have been built
    another way (its own map, changed parameters), so `with_table` adds a digest of its table.
    """
    spec = env.spec
    return {"env": spec.id, "env_class": f"{type(env).__module__}.{type(env).__qualname__}",
            "env_kwargs": spec.kwargs, "max_steps": spec.max_steps, "code": _code_digest(),
            "table": cached_values.digest_arrays(env.transition_table()) if with_table else None}
