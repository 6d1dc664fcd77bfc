"""Contextual bandits: choose an ad knowing something about the user.

The simulator: each impression comes from a user with a device (mobile, desktop, tablet), an age
group (18-24, 25-34, 35-54, 55+) and a past-click bucket (0, 1, 2+). Their feature vector is
x = [1, one-hot device (3), one-hot age (4), one-hot past clicks (3)] (11 numbers), and ad a is
clicked with probability sigmoid(w_a . x) (a logistic click model per ad, weights fixed by a
seed). The oracle shows each user the ad with the highest click probability.

Strategies take the context x [d] (a float vector) with the same pure-function shape as the
non-contextual ones:

    c = contextual.linucb(alpha=1.0)
    state = c.init(n_arms, n_features)
    arm = c.select(state, x, key, t)
    state = c.update(state, x, arm, reward)
    probs = c.probs(state, x, t, key)

    linucb(alpha)                  disjoint LinUCB (Li et al. 2010), Sherman-Morrison updates
    linear_thompson(v)             linear Thompson sampling (Agrawal & Goyal 2013)
    segment_thompson()             Beta-Bernoulli Thompson sampling per user segment (36 here)
    q_table_epsilon_greedy(eps)    the book's framing: a one-step Q-table over segments x ads,
                                   Q(s, a) += alpha (r - Q(s, a)) (gamma = 0: each impression ends)
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import qlearn.exploration as exploration
from qlearn.cache import programs
from qlearn.bandits import _sampling
from qlearn.bandits.simulate import SimResult, check_memory, check_sizes, compiler_options, split_runs, step_keys
from qlearn.errors import QlearnError
from qlearn.limits import check_finite

DEVICES = ("mobile", "desktop", "tablet")
AGES = ("18-24", "25-34", "35-54", "55+")
PAST_CLICKS = ("0", "1", "2+")
N_FEATURES = 1 + len(DEVICES) + len(AGES) + len(PAST_CLICKS)
N_SEGMENTS = len(DEVICES) * len(AGES) * len(PAST_CLICKS)


# -- the simulator -------------------------------------------------------------------------------
def segment_of(x: jax.Array) -> jax.Array:
    """int32 segment (device, age, past clicks) of a feature vector [..., 11], in 0..35."""
    device = jnp.argmax(x[..., 1:4], -1)
    age = jnp.argmax(x[..., 4:8], -1)
    clicks = jnp.argmax(x[..., 8:11], -1)
    return (device * 12 + age * 3 + clicks).astype(jnp.int32)


def _category(u: jax.Array, probs: tuple[float, ...]) -> jax.Array:
    return jnp.sum(u[..., None] >= jnp.cumsum(jnp.asarray(probs))[:-1], -1)


@dataclasses.dataclass(frozen=True)
class AdClickSimulator:
    """Users with features and a logistic click model per ad.

    Attributes:
        weights: [A, 11] float32 logistic weights (w_a . x is the log-odds of a click).
        device_probs, age_probs, clicks_probs: how often each feature value occurs.
    """

    weights: jax.Array
    device_probs: tuple = (0.6, 0.3, 0.1)
    age_probs: tuple = (0.25, 0.35, 0.25, 0.15)
    clicks_probs: tuple = (0.6, 0.3, 0.1)

    @property
    def n_arms(self) -> int:
        return int(self.weights.shape[0])

    n_features = N_FEATURES
    n_segments = N_SEGMENTS

    def contexts(self, key: jax.Array, n: int) -> jax.Array:
        """[n, 11] feature vectors of n random users."""
        u = _sampling.uniform(key, (3, n))
        device = _category(u[0], self.device_probs)
        age = _category(u[1], self.age_probs)
        clicks = _category(u[2], self.clicks_probs)
        return jnp.concatenate([jnp.ones((n, 1)), jax.nn.one_hot(device, 3), jax.nn.one_hot(age, 4),
                                jax.nn.one_hot(clicks, 3)], axis=-1)

    def click_probs(self, x: jax.Array) -> jax.Array:
        """[..., A] click probability of each ad for users x [..., 11]."""
        return jax.nn.sigmoid(x @ self.weights.T)

    def oracle(self, x: jax.Array) -> jax.Array:
        """[...] the ad the oracle shows each user (highest click probability)."""
        return jnp.argmax(self.click_probs(x), -1).astype(jnp.int32)


def ad_click_simulator(n_ads: int = 5, seed: int = 0, base_rate: float = 0.05, spread: float = 0.6) -> AdClickSimulator:
    """A simulator with `n_ads` ads whose weights are drawn once from `seed`.

    The bias of every ad is logit(base_rate); each feature shifts the log-odds by N(0, spread^2),
    so which ad is best depends on the user.
    """
    if n_ads < 2:
        raise QlearnError(f"a contextual bandit needs at least 2 ads, got {n_ads}.")
    rng = np.random.default_rng(seed)
    weights = rng.normal(0.0, spread, (n_ads, N_FEATURES))
    weights[:, 0] = np.log(base_rate / (1 - base_rate)) + rng.normal(0.0, 0.1, n_ads)
    return AdClickSimulator(weights=jnp.asarray(weights, jnp.float32))


# -- strategies ----------------------------------------------------------------------------------
@struct.dataclass
class LinearState:
    """Disjoint linear models, one per arm.

    Attributes:
        a_inv: [A, d, d] inverse of each arm's design matrix I + sum x x^T.
        b: [A, d] sum of r x per arm; theta: [A, d] = a_inv @ b (kept up to date).
        params: dict of float32 hyperparameters (alpha or v).
    """

    a_inv: jax.Array
    b: jax.Array
    theta: jax.Array
    params: dict


@struct.dataclass
class SegmentState:
    """Per-segment tables [S, A]: pulls, reward sums and Q-values, plus hyperparameters."""

    counts: jax.Array
    sums: jax.Array
    q: jax.Array
    params: dict


def _posterior_sampling(draw: Callable):
    """select, batch_select and probs of a Thompson-style strategy whose `draw(state, x, key,
    shape=())` samples every arm's value from its posterior: pick the arm with the largest draw;
    probs by Monte Carlo over PROBS_SAMPLES draws."""
    from qlearn.bandits.strategies import PROBS_SAMPLES

    def select(state, x, key, t):
        return jnp.argmax(draw(state, x, key)).astype(jnp.int32)

    def batch_select(states, xs, key, t):
        return jnp.argmax(draw(states, xs, key), -1).astype(jnp.int32)

    def probs(state, x, t, key):
        samples = draw(state, x, key, (PROBS_SAMPLES,))
        return jax.nn.one_hot(jnp.argmax(samples, -1), samples.shape[-1]).mean(0)

    return select, batch_select, probs


@dataclasses.dataclass(frozen=True)
class ContextualStrategy:
    """A contextual strategy: init(n_arms, n_features), select(state, x, key, t), update(state, x, arm,
    reward), probs(state, x, t, key); batch_select(states, xs, key, t) for R runs at once, if faster;
    bernoulli_only: it models click rates (a Beta posterior), so rewards must lie in [0, 1]."""

    name: str
    init: Callable
    select: Callable
    update: Callable
    probs: Callable
    batch_select: Callable | None = None
    bernoulli_only: bool = False

    def select_many(self, states, xs, key, t):
        """[R] arms for R runs' states and contexts xs [R, d]."""
        if self.batch_select is not None:
            return self.batch_select(states, xs, key, t)
        keys = jax.random.split(key, xs.shape[0])
        return jax.vmap(self.select, (0, 0, 0, None))(states, xs, keys, t)


def _linear_init(params):
    def init(n_arms: int, n_features: int) -> LinearState:
        eye = jnp.broadcast_to(jnp.eye(n_features, dtype=jnp.float32), (n_arms, n_features, n_features))
        zeros = jnp.zeros((n_arms, n_features), jnp.float32)
        return LinearState(a_inv=eye, b=zeros, theta=zeros, params=params)
    return init


def linear_update(state: LinearState, x, arm, reward) -> LinearState:
    """Sherman-Morrison: A_a^-1 -= (A_a^-1 x)(A_a^-1 x)^T / (1 + x^T A_a^-1 x); b_a += r x.

    Only the pulled arm changes: its A_a^-1 x, its rank-1 update and its theta = A_a^-1 b_a are
    computed for that arm alone. The products are written as elementwise products summed over
    the rows of the (symmetric) matrix, and the pulled arm's new values are put back by a select
    over every arm: on CPU, XLA turned `@` on a vmapped batch of 11 x 11 matrices into hundreds of
    tiny matrix products (most of a step's time), and a sum along rows of 11 contiguous numbers is
    vectorised where a sum along columns is not.
    """
    pulled = jnp.arange(state.b.shape[-2]) == arm  # [A]
    a_inv_arm, b_arm = state.a_inv[arm], state.b[arm] + reward * x
    a_inv_x = jnp.sum(a_inv_arm * x[:, None], 0)  # A^-1 x, as x^T A^-1 (A^-1 is symmetric)
    a_inv_arm = a_inv_arm - a_inv_x[:, None] * a_inv_x[None, :] / (1.0 + jnp.sum(a_inv_x * x))
    theta_arm = jnp.sum(a_inv_arm * b_arm[:, None], 0)
    return state.replace(a_inv=jnp.where(pulled[:, None, None], a_inv_arm, state.a_inv),
                         b=jnp.where(pulled[:, None], b_arm, state.b),
                         theta=jnp.where(pulled[:, None], theta_arm, state.theta))


def _linear_stats(state: LinearState, x):
    """[..., A] predicted reward theta_a . x and its variance x^T A_a^-1 x.

    x^T A_a^-1 is summed over the matrix's rows, along contiguous numbers (see `linear_update`).
    """
    x_arms = jnp.expand_dims(x, -2)  # [..., 1, d]
    mean = jnp.sum(state.theta * x_arms, -1)
    x_a_inv = jnp.sum(state.a_inv * jnp.expand_dims(x_arms, -1), -2)  # [..., A, d]
    return mean, jnp.maximum(jnp.sum(x_a_inv * x_arms, -1), 0.0)


def _argmax_random_ties(scores, key):
    """argmax over the last axis, ties at random (a fresh model scores every arm alike)."""
    jitter = _sampling.uniform(key, scores.shape) * 1e-6
    return jnp.argmax(scores + jitter, -1).astype(jnp.int32)


def linucb(alpha: float = 1.0) -> ContextualStrategy:
    """Disjoint LinUCB: the arm with the largest theta_a . x + alpha sqrt(x^T A_a^-1 x)."""
    alpha = check_finite(alpha, "LinUCB alpha", least=0.0)

    def scores(state, x):
        mean, variance = _linear_stats(state, x)
        return mean + jnp.expand_dims(state.params["alpha"], -1) * jnp.sqrt(variance)

    def select(state, x, key, t):
        return _argmax_random_ties(scores(state, x), key)

    def batch_select(states, xs, key, t):
        return _argmax_random_ties(scores(states, xs), key)

    def probs(state, x, t, key=None):
        return exploration.greedy_probs(scores(state, x))

    return ContextualStrategy(f"linucb:{alpha:g}", _linear_init({"alpha": jnp.float32(alpha)}), select,
                              linear_update, probs, batch_select)


def linear_thompson(v: float = 0.5) -> ContextualStrategy:
    """Linear Thompson sampling: theta_a ~ N(theta_hat_a, v^2 A_a^-1), the arm with the largest x . theta_a.

    Only x . theta_a matters, and it is N(theta_hat_a . x, v^2 x^T A_a^-1 x) exactly, so one normal
    per arm replaces a d-dimensional draw.
    """
    v = check_finite(v, "linear Thompson's v", least=0.0)

    def draw(state, x, key, shape=()):
        mean, variance = _linear_stats(state, x)
        noise = jax.random.normal(key, (*shape, *mean.shape))
        return mean + jnp.expand_dims(state.params["v"], -1) * jnp.sqrt(variance) * noise

    select, batch_select, probs = _posterior_sampling(draw)

    return ContextualStrategy(f"linear-thompson:{v:g}", _linear_init({"v": jnp.float32(v)}), select, linear_update,
                              probs, batch_select)


def _segment_init(params, n_segments):
    def init(n_arms: int, n_features: int | None = None) -> SegmentState:
        zeros = jnp.zeros((n_segments, n_arms), jnp.float32)
        return SegmentState(counts=zeros, sums=zeros, q=zeros, params=params)
    return init


def segment_update(state: SegmentState, segment, arm, reward) -> SegmentState:
    """One sample-average (or constant alpha) step of Q(segment, arm) toward the reward."""
    one = jax.nn.one_hot(segment, state.counts.shape[0])[:, None] * jax.nn.one_hot(arm, state.counts.shape[1])[None, :]
    counts = state.counts + one
    step = state.params["alpha"] if "alpha" in state.params else 1.0 / jnp.maximum(counts, 1.0)
    return state.replace(counts=counts, sums=state.sums + one * reward, q=state.q + one * step * (reward - state.q))


def segment_thompson(segment_fn: Callable = segment_of, n_segments: int = N_SEGMENTS) -> ContextualStrategy:
    """Beta(1, 1)-Bernoulli Thompson sampling with a separate posterior per user segment.

    `segment_fn(x) -> int32` maps a context to its segment (default: the simulator's 36).
    """
    def draw(state, x, key, shape=()):
        row = jnp.take_along_axis(state.counts, segment_fn(x)[..., None, None], -2)[..., 0, :] \
            if state.counts.ndim == 3 else state.counts[segment_fn(x)]
        sums = jnp.take_along_axis(state.sums, segment_fn(x)[..., None, None], -2)[..., 0, :] \
            if state.sums.ndim == 3 else state.sums[segment_fn(x)]
        a, b = 1.0 + sums, 1.0 + jnp.maximum(row - sums, 0.0)
        return _sampling.draw_beta(key, a, b, shape)

    select, batch_select, probs = _posterior_sampling(draw)

    def update(state, x, arm, reward):
        return segment_update(state, segment_fn(x), arm, reward)

    return ContextualStrategy("segment-thompson", _segment_init({}, n_segments), select, update, probs, batch_select,
                              bernoulli_only=True)


def q_table_epsilon_greedy(epsilon: float = 0.1, alpha: float | None = None, segment_fn: Callable = segment_of,
                           n_segments: int = N_SEGMENTS) -> ContextualStrategy:
    """Epsilon-greedy over a Q-table of segments x ads: the book's one-step Q-learning view.

    With gamma = 0 the Q-learning target is just the reward, so Q(s, a) += alpha (r - Q(s, a));
    alpha None uses 1/N(s, a) (sample averages).
    """
    epsilon = check_finite(epsilon, "epsilon", 0.0, 1.0)
    if alpha is not None:
        alpha = check_finite(alpha, "alpha", 0.0, 1.0)
    params = {"epsilon": jnp.float32(epsilon)} | ({} if alpha is None else {"alpha": jnp.float32(alpha)})

    def select(state, x, key, t):
        return exploration.epsilon_greedy(state.q[segment_fn(x)], jax.random.uniform(key), state.params["epsilon"])

    def probs(state, x, t, key=None):
        return exploration.epsilon_greedy_probs(state.q[segment_fn(x)], state.params["epsilon"])

    def update(state, x, arm, reward):
        return segment_update(state, segment_fn(x), arm, reward)

    return ContextualStrategy(f"q-table-epsilon-greedy:{epsilon:g}", _segment_init(params, n_segments), select, update,
                              probs)


REGISTRY = {"linucb": (linucb, 1.0), "linear-thompson": (linear_thompson, 0.5),
            "segment-thompson": (segment_thompson, None), "q-table-epsilon-greedy": (q_table_epsilon_greedy, 0.1)}


def parse(spec: str) -> ContextualStrategy:
    """A contextual strategy from `name[:param]`, e.g. "linucb:0.5"."""
    name, _, param = spec.strip().lower().partition(":")
    if name not in REGISTRY:
        raise QlearnError(f"unknown contextual strategy {spec!r}; known ones are {', '.join(REGISTRY)}.")
    constructor, default = REGISTRY[name]
    if default is None:
        return constructor()
    try:
        return constructor(float(param) if param else default)
    except ValueError:
        raise QlearnError(f"strategy parameter in {spec!r} is not a number.") from None


# -- simulation ----------------------------------------------------------------------------------
def _block(env: AdClickSimulator, strategy: ContextualStrategy, horizon: int, runs: int, sharded: bool):
    n_arms = env.n_arms

    def simulate_block(key):
        if sharded:
            key = jax.random.fold_in(key, jax.lax.axis_index("runs"))
        states = jax.vmap(lambda _: strategy.init(n_arms, env.n_features))(jnp.arange(runs))
        zeros = jnp.zeros(runs, jnp.float32)

        def step(carry, xs):
            t, (context_key, select_key, reward_key) = xs
            states, total, regret, pulls, optimal_late, reward_late = carry
            xs = env.contexts(context_key, runs)
            click_probs = env.click_probs(xs)
            arm = strategy.select_many(states, xs, select_key, t)
            chosen = jnp.take_along_axis(click_probs, arm[:, None], -1)[:, 0]
            reward = (_sampling.uniform(reward_key, (runs,)) < chosen).astype(jnp.float32)
            states = jax.vmap(strategy.update)(states, xs, arm, reward)
            best = click_probs.max(-1)
            late = (t >= horizon - 100).astype(jnp.float32)
            carry = (states, total + reward, regret + best - chosen, pulls + jax.nn.one_hot(arm, n_arms),
                     optimal_late + late * (chosen >= best), reward_late + late * reward)
            return carry, jnp.sum(regret + best - chosen)

        carry = (states, zeros, zeros, jnp.zeros((runs, n_arms)), zeros, zeros)
        (_, total, regret, pulls, optimal_late, reward_late), curve = jax.lax.scan(step, carry, (jnp.arange(horizon), step_keys(key, horizon, 3)))
        window = min(100, horizon)
        per_run = dict(total_reward=total, pseudo_regret=regret, pulls=pulls,
                       optimal_last100=optimal_late / window, reward_last100=reward_late / window)
        return per_run, (jax.lax.psum(curve, "runs") if sharded else curve)

    return simulate_block


def simulate(env: AdClickSimulator, strategy: ContextualStrategy, horizon: int, runs: int, key) -> SimResult:
    """Run a contextual strategy on the simulator: regret is against the oracle, user by user.

    `chose_best` is whether a run agreed with the oracle on more than half of its last 100 users;
    `clicks_lost` is the regret in expected clicks (the pseudo-regret).
    """
    check_sizes(horizon, runs)
    check_memory(env.n_arms, lambda: strategy.init(env.n_arms, env.n_features), horizon, runs,
                 f"simulating {strategy.name}")
    mesh = split_runs(runs)
    if mesh is None:
        program = _block(env, strategy, horizon, runs, False)
    else:
        from jax.sharding import PartitionSpec as P

        block = _block(env, strategy, horizon, runs // mesh.size, True)
        program = jax.shard_map(block, mesh=mesh, in_specs=P(), out_specs=(P("runs"), P()), check_vma=False)
    started = time.perf_counter()
    compiled = programs.compiled("contextual_simulation", program, (key,), compiler_options=compiler_options(),
                                 structure=(env, strategy, horizon, runs, mesh is not None))
    compile_seconds = time.perf_counter() - started
    started = time.perf_counter()
    per_run, curve = jax.block_until_ready(compiled(key))
    run_seconds = time.perf_counter() - started
    per_run = {name: np.asarray(value) for name, value in per_run.items()}
    return SimResult(strategy=strategy.name, bandit="contextual ad clicks", horizon=int(horizon), runs=int(runs),
                     clicks_lost=per_run["pseudo_regret"], chose_best=per_run["optimal_last100"] > 0.5,
                     regret_curve=np.asarray(curve) / runs, lai_robbins_bound=None, compile_seconds=compile_seconds,
                     run_seconds=run_seconds, **per_run)


def oracle_clicks(env: AdClickSimulator, n_users: int, key) -> float:
    """Expected clicks per user of the oracle policy, estimated on n_users random users."""
    probs = env.click_probs(env.contexts(key, n_users))
    return float(probs.max(-1).mean())
