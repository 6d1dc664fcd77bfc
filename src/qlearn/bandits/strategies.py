"""Multi-armed bandit strategies as pure init / select / update functions.

Every strategy keeps the same small state (`ArmState`: per-arm pull counts, reward sums and the
estimates it acts on) plus its numeric hyperparameters as arrays in `state.params`, so
`jax.vmap` runs many seeds, or a grid of epsilons, in one program:

    s = strategies.thompson()
    state = s.init(n_arms)
    arm = s.select(state, key, t)          # int32, t = 0-based step (pulls made so far)
    state = s.update(state, arm, reward)
    probs = s.probs(state, t, key)         # [A] probabilities `select` would use at step t

`probs` is exact where a closed form exists (greedy, epsilon-greedy, softmax, the UCB family:
ties split evenly) and a Monte Carlo estimate of 1,000 posterior draws for Thompson sampling.
`select_many(states, key, t)` chooses for a whole batch of runs at once; `simulate` uses it, and
Thompson sampling overrides it with one batched posterior draw (see `_sampling`).

Strategies and their CLI spellings (`name[:param]`, the default in brackets):

    random                      uniform over the arms
    greedy                      the best estimate so far, ties at random
    epsilon-greedy[:0.1]        random with probability epsilon, else greedy
    epsilon-decay[:0.999]       epsilon-greedy starting at 1, times the factor each step, floor 0.01
    softmax[:0.1]               Boltzmann on the estimates with temperature tau
    ucb[:2]                     Q + C sqrt(ln t / N), untried arms first (Sutton & Barto 2.7)
    ucb1                        ucb with C = sqrt(2) (Auer et al. 2002)
    kl-ucb[:0]                  the largest q with N kl(Q, q) <= ln t + c ln ln t (Bernoulli)
    bayes-ucb[:0]               the 1 - 1/((t+1) ln(t+2)^c) quantile of the Beta posterior
    thompson                    Beta(1, 1)-Bernoulli Thompson sampling
    thompson-gaussian[:1]       Normal posterior, N(0, 1) prior, known reward std (the param)
    optimistic[:5]              greedy from initial values q0, constant step 0.1 (Sutton & Barto 2.6)
    sw-ucb[:1000]               UCB1 on the last `window` pulls only (Garivier & Moulines 2011)
    discounted-thompson[:0.99]  Beta-Bernoulli with counts discounted by gamma each step
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

import qlearn.exploration as exploration
from qlearn.bandits import _sampling
from qlearn.errors import QlearnError
from qlearn.limits import check_count, check_finite

PROBS_SAMPLES = 1000  # posterior draws behind a Monte Carlo `probs`


@struct.dataclass
class ArmState:
    """What a strategy knows after some pulls.

    Attributes:
        counts: [A] float32 pulls of each arm (discounted or windowed for the non-stationary ones).
        sums: [A] float32 reward totals matching `counts`.
        values: [A] float32 the estimates greedy choices act on (sample means unless a constant
            step size or optimistic start says otherwise).
        pulls: int32 updates so far.
        params: dict of float32 hyperparameter arrays (epsilon, c, tau, ...): vmappable.
        window_arms, window_rewards: [W] ring buffer of the last pulls (sliding window), else None.
    """

    counts: jax.Array
    sums: jax.Array
    values: jax.Array
    pulls: jax.Array
    params: dict
    window_arms: jax.Array | None = None
    window_rewards: jax.Array | None = None

    def means(self) -> jax.Array:
        """[A] sample mean reward of each arm (0 for an untried arm)."""
        return self.sums / jnp.maximum(self.counts, 1e-12)


@dataclasses.dataclass(frozen=True)
class Strategy:
    """A bandit strategy: pure functions over an `ArmState`. Fields are set by the constructors.

    Attributes:
        name: the CLI spelling, e.g. "epsilon-greedy:0.1".
        init: (n_arms) -> ArmState.
        select: (state, key, t) -> int32 arm.
        update: (state, arm, reward) -> ArmState.
        probs: (state, t, key) -> [A] selection probabilities.
        batch_select: optional (states [R], key, t) -> [R] arms, faster than vmapping `select`.
        bernoulli_only: the strategy assumes rewards in [0, 1] (a Beta posterior or Bernoulli KL).
        probs_use_time: `probs` depends on t, not only on the state (UCB's ln t); False lets an
            offline pass reuse the probabilities until the next update (Thompson's Monte Carlo
            probabilities cost PROBS_SAMPLES posterior draws each).
        probs_sampled: `probs` is a Monte Carlo estimate over PROBS_SAMPLES posterior draws (the
            Thompson family): costly with many arms, and exact only to its sampling error.
    """

    name: str
    init: Callable
    select: Callable
    update: Callable
    probs: Callable
    batch_select: Callable | None = None
    bernoulli_only: bool = False
    probs_use_time: bool = True
    probs_sampled: bool = False

    def select_many(self, states: ArmState, key: jax.Array, t) -> jax.Array:
        """[R] arms for a batch of R runs' states (leading axis R) at step t."""
        if self.batch_select is not None:
            return self.batch_select(states, key, t)
        runs = states.counts.shape[0]
        return jax.vmap(self.select, (0, 0, None))(states, jax.random.split(key, runs), t)


# -- shared pieces -------------------------------------------------------------------------------
def _params(**values) -> dict:
    return {name: jnp.asarray(value, jnp.float32) for name, value in values.items()}


def _init(params: dict, initial_value: float = 0.0, window: int | None = None):
    def init(n_arms: int) -> ArmState:
        zeros = jnp.zeros(n_arms, jnp.float32)
        buffers = {}
        if window is not None:
            buffers = {"window_arms": jnp.full(window, -1, jnp.int32),
                       "window_rewards": jnp.zeros(window, jnp.float32)}
        return ArmState(counts=zeros, sums=zeros, values=zeros + initial_value, pulls=jnp.int32(0),
                        params=dict(params), **buffers)
    return init


def sample_average_update(state: ArmState, arm, reward) -> ArmState:
    """counts[a] += 1, sums[a] += r, values[a] += step (r - values[a]); step = 1/N or params alpha."""
    one = jax.nn.one_hot(arm, state.counts.shape[-1], dtype=jnp.float32)
    counts = state.counts + one
    step = state.params["alpha"] if "alpha" in state.params else 1.0 / jnp.maximum(jnp.dot(one, counts), 1.0)
    values = state.values + one * step * (reward - state.values)
    return state.replace(counts=counts, sums=state.sums + one * reward, values=values, pulls=state.pulls + 1)


def discounted_update(state: ArmState, arm, reward) -> ArmState:
    """Every arm's counts and sums shrink by gamma, then the pulled arm's grow (Raj & Kalyani 2017)."""
    gamma = state.params["gamma"]
    one = jax.nn.one_hot(arm, state.counts.shape[-1], dtype=jnp.float32)
    counts = gamma * state.counts + one
    sums = gamma * state.sums + one * reward
    return state.replace(counts=counts, sums=sums, values=sums / jnp.maximum(counts, 1e-12), pulls=state.pulls + 1)


def window_update(state: ArmState, arm, reward) -> ArmState:
    """Add this pull and forget the one `window` pulls ago (a ring buffer)."""
    n_arms = state.counts.shape[-1]
    slot = state.pulls % state.window_arms.shape[-1]
    old_arm, old_reward = state.window_arms[slot], state.window_rewards[slot]
    old = jax.nn.one_hot(old_arm, n_arms, dtype=jnp.float32)  # all zeros while the slot is empty (-1)
    new = jax.nn.one_hot(arm, n_arms, dtype=jnp.float32)
    counts = state.counts - old + new
    sums = state.sums - old * old_reward + new * reward
    return state.replace(counts=counts, sums=sums, values=sums / jnp.maximum(counts, 1e-12), pulls=state.pulls + 1,
                         window_arms=state.window_arms.at[slot].set(arm),
                         window_rewards=state.window_rewards.at[slot].set(reward))


def _tie_uniform(key):
    return jax.random.uniform(key)


def _greedy_strategy(name, params, index_fn, update=sample_average_update, initial_value=0.0, window=None,
                     bernoulli_only=False) -> Strategy:
    """A strategy that pulls the arm with the largest index(state, t), ties at random."""
    def select(state, key, t):
        return exploration.greedy(index_fn(state, t), _tie_uniform(key))

    def probs(state, t, key=None):
        return exploration.greedy_probs(index_fn(state, t))

    return Strategy(name, _init(params, initial_value, window), select, update, probs,
                    bernoulli_only=bernoulli_only)


def _untried_first(index, counts):
    return jnp.where(counts > 0, index, jnp.inf)


# -- the strategies ------------------------------------------------------------------------------
def random() -> Strategy:
    """Uniformly random arms: the baseline every strategy must beat."""
    def select(state, key, t):
        return jax.random.randint(key, (), 0, state.counts.shape[-1], jnp.int32)

    def probs(state, t, key=None):
        return jnp.full(state.counts.shape, 1.0 / state.counts.shape[-1])

    return Strategy("random", _init({}), select, sample_average_update, probs)


def greedy() -> Strategy:
    """Always the best sample mean so far (untried arms count as 0), ties at random."""
    return _greedy_strategy("greedy", {}, lambda state, t: state.values)


def _epsilon_at(state, t):
    p = state.params
    return jnp.maximum(p["epsilon"] * p["decay"] ** jnp.asarray(t, jnp.float32), p["min_epsilon"])


def epsilon_greedy(epsilon: float = 0.1, decay: float | None = None, min_epsilon: float = 0.01) -> Strategy:
    """A random arm with probability epsilon_t = max(epsilon * decay^t, min_epsilon), else greedy.

    Without `decay` epsilon stays constant (and `min_epsilon` is ignored).
    """
    _check_unit("epsilon", epsilon)
    _check_unit("min_epsilon", min_epsilon)
    if decay is not None:
        _check_unit("the epsilon decay factor", decay)
    name = f"epsilon-greedy:{epsilon:g}" if decay is None else f"epsilon-decay:{decay:g}"
    params = _params(epsilon=epsilon, decay=1.0 if decay is None else decay,
                     min_epsilon=0.0 if decay is None else min_epsilon)

    def select(state, key, t):
        return exploration.epsilon_greedy(state.values, jax.random.uniform(key), _epsilon_at(state, t))

    def probs(state, t, key=None):
        return exploration.epsilon_greedy_probs(state.values, _epsilon_at(state, t))

    return Strategy(name, _init(params), select, sample_average_update, probs)


def softmax(tau: float = 0.1) -> Strategy:
    """Boltzmann exploration: arm a with probability proportional to exp(Q_a / tau)."""
    tau = check_finite(tau, "the softmax temperature", least=0.0, strict=True)

    def select(state, key, t):
        return exploration.boltzmann(state.values, jax.random.uniform(key), state.params["tau"])

    def probs(state, t, key=None):
        return exploration.boltzmann_probs(state.values, state.params["tau"])

    return Strategy(f"softmax:{tau:g}", _init(_params(tau=tau)), select, sample_average_update, probs)


def ucb_index(state: ArmState, t) -> jax.Array:
    """[A] Q + c sqrt(ln t / N), +inf for untried arms; t = pulls so far (ln of at least 1)."""
    log_t = jnp.log(jnp.maximum(jnp.asarray(t, jnp.float32), 1.0))
    bonus = state.params["c"] * jnp.sqrt(log_t / jnp.maximum(state.counts, 1e-12))
    return _untried_first(state.means() + bonus, state.counts)


def ucb(c: float = 2.0) -> Strategy:
    """Sutton & Barto's UCB: argmax Q + c sqrt(ln t / N), each untried arm first."""
    c = check_finite(c, "the UCB exploration constant c", least=0.0)
    return _greedy_strategy(f"ucb:{c:g}", _params(c=c), ucb_index)


def ucb1() -> Strategy:
    """UCB1 of Auer, Cesa-Bianchi & Fischer (2002): `ucb` with c = sqrt(2)."""
    return dataclasses.replace(ucb(math.sqrt(2.0)), name="ucb1")


def bernoulli_kl(p: jax.Array, q: jax.Array) -> jax.Array:
    """KL(Bernoulli(p) || Bernoulli(q)), clipped away from 0 and 1."""
    eps = 1e-7
    p, q = jnp.clip(p, eps, 1 - eps), jnp.clip(q, eps, 1 - eps)
    return p * jnp.log(p / q) + (1 - p) * jnp.log((1 - p) / (1 - q))


def kl_ucb_index(state: ArmState, t, iterations: int = 24) -> jax.Array:
    """[A] max {q >= mean : N kl(mean, q) <= ln t + c ln ln t}, by bisection; +inf if untried."""
    log_t = jnp.log(jnp.maximum(jnp.asarray(t, jnp.float32), 1.0))
    level = (log_t + state.params["c"] * jnp.log(jnp.maximum(log_t, 1.0))) / jnp.maximum(state.counts, 1e-12)
    mean = jnp.clip(state.means(), 0.0, 1.0)

    def halve(_, bounds):
        low, high = bounds
        mid = 0.5 * (low + high)
        inside = bernoulli_kl(mean, mid) <= level
        return jnp.where(inside, mid, low), jnp.where(inside, high, mid)

    low, _ = jax.lax.fori_loop(0, iterations, halve, (mean, jnp.ones_like(mean)))
    return _untried_first(low, state.counts)


def kl_ucb(c: float = 0.0) -> Strategy:
    """KL-UCB for rewards in [0, 1] (Garivier & Cappe 2011); c = 0 as they recommend in practice."""
    c = check_finite(c, "the KL-UCB constant c", least=0.0)
    return _greedy_strategy(f"kl-ucb:{c:g}", _params(c=c), kl_ucb_index, bernoulli_only=True)


def beta_quantile(a: jax.Array, b: jax.Array, level: jax.Array, iterations: int = 16, low=None) -> jax.Array:
    """The `level` quantile of Beta(a, b), by bisection on the regularised incomplete beta.

    `low` is a known lower bound (the posterior mean for levels above 1/2) that narrows the search.
    """
    def halve(_, bounds):
        low, high = bounds
        mid = 0.5 * (low + high)
        below = jax.scipy.special.betainc(a, b, mid) < level
        return jnp.where(below, mid, low), jnp.where(below, high, mid)

    start = jnp.zeros_like(a) if low is None else low
    low, high = jax.lax.fori_loop(0, iterations, halve, (start, jnp.ones_like(a)))
    return 0.5 * (low + high)


def bayes_ucb_index(state: ArmState, t) -> jax.Array:
    """[A] the 1 - 1/((t+1) ln(t+2)^c) quantile of each arm's Beta(1 + S, 1 + N - S) posterior."""
    t = jnp.asarray(t, jnp.float32)
    level = 1.0 - 1.0 / ((t + 1.0) * jnp.log(t + 2.0) ** state.params["c"])
    a = state.params["prior_alpha"] + state.sums
    b = state.params["prior_beta"] + state.counts - state.sums
    return beta_quantile(a, b, level, low=jnp.where(level >= 0.5, a / (a + b) * 0.999, 0.0))


def bayes_ucb(c: float = 0.0) -> Strategy:
    """Bayes-UCB of Kaufmann, Cappe & Garivier (2012) on a Beta(1, 1) prior (rewards in [0, 1])."""
    c = check_finite(c, "the Bayes-UCB constant c", least=0.0)
    return _greedy_strategy(f"bayes-ucb:{c:g}", _params(c=c, prior_alpha=1.0, prior_beta=1.0), bayes_ucb_index,
                            bernoulli_only=True)


def _param(state: ArmState, name: str) -> jax.Array:
    """A hyperparameter shaped to broadcast against [..., A] (it is [...] in a batch of states)."""
    return jnp.expand_dims(state.params[name], -1)


def _beta_posterior(state: ArmState):
    a = _param(state, "prior_alpha") + state.sums
    b = _param(state, "prior_beta") + jnp.maximum(state.counts - state.sums, 0.0)
    return a, b


def _thompson_strategy(name, params, update, small_shapes: bool) -> Strategy:
    """Beta-Bernoulli Thompson sampling: pull the arm whose posterior draw is largest."""
    def draw(states, key, batch_shape):
        a, b = _beta_posterior(states)
        return _sampling.draw_beta(key, a, b, batch_shape, small_shapes)

    def select(state, key, t):
        return jnp.argmax(draw(state, key, ())).astype(jnp.int32)

    def batch_select(states, key, t):
        return jnp.argmax(draw(states, key, ()), axis=-1).astype(jnp.int32)

    def probs(state, t, key):
        samples = draw(state, key, (PROBS_SAMPLES,))
        return jax.nn.one_hot(jnp.argmax(samples, -1), samples.shape[-1]).mean(0)

    return Strategy(name, _init(params), select, update, probs, batch_select=batch_select, bernoulli_only=True,
                    probs_use_time=False, probs_sampled=True)


def thompson(prior_alpha: float = 1.0, prior_beta: float = 1.0) -> Strategy:
    """Thompson sampling with a Beta(prior_alpha, prior_beta) prior on each arm's click rate.

    The posterior after S clicks in N pulls is Beta(prior_alpha + S, prior_beta + N - S).
    """
    prior_alpha, prior_beta = _check_beta_prior(prior_alpha, prior_beta)
    small = min(prior_alpha, prior_beta) < 1
    return _thompson_strategy("thompson", _params(prior_alpha=prior_alpha, prior_beta=prior_beta),
                              sample_average_update, small)


def discounted_thompson(gamma: float = 0.99, prior_alpha: float = 1.0, prior_beta: float = 1.0) -> Strategy:
    """Thompson sampling on discounted counts, for click rates that drift (Raj & Kalyani 2017)."""
    _check_unit("gamma", gamma)
    prior_alpha, prior_beta = _check_beta_prior(prior_alpha, prior_beta)
    params = _params(gamma=gamma, prior_alpha=prior_alpha, prior_beta=prior_beta)
    return _thompson_strategy(f"discounted-thompson:{gamma:g}", params, discounted_update,
                              min(prior_alpha, prior_beta) < 1)


def _gaussian_posterior(state: ArmState):
    prior_var, noise_var = _param(state, "prior_var"), _param(state, "noise_var")
    precision = 1.0 / prior_var + state.counts / noise_var
    mean = (_param(state, "prior_mean") / prior_var + state.sums / noise_var) / precision
    return mean, jax.lax.rsqrt(precision)


def thompson_gaussian(noise_std: float = 1.0, prior_mean: float = 0.0, prior_std: float = 1.0) -> Strategy:
    """Thompson sampling for Gaussian rewards of known std: each arm's mean ~ N(prior_mean, prior_std^2).

    The posterior after N pulls summing to S has precision 1/prior_var + N/noise_var and mean
    (prior_mean/prior_var + S/noise_var) / precision. The defaults fit the Sutton-Barto testbed.
    """
    noise_std = check_finite(noise_std, "the reward noise std", least=0.0, strict=True)
    prior_std = check_finite(prior_std, "the prior std", least=0.0, strict=True)
    prior_mean = check_finite(prior_mean, "the prior mean")
    params = _params(noise_var=noise_std**2, prior_mean=prior_mean, prior_var=prior_std**2)

    def draw(state, key, shape):
        mean, std = _gaussian_posterior(state)
        return mean + std * jax.random.normal(key, (*shape, *mean.shape))

    def select(state, key, t):
        return jnp.argmax(draw(state, key, ())).astype(jnp.int32)

    def batch_select(states, key, t):
        return jnp.argmax(draw(states, key, ()), -1).astype(jnp.int32)

    def probs(state, t, key):
        samples = draw(state, key, (PROBS_SAMPLES,))
        return jax.nn.one_hot(jnp.argmax(samples, -1), samples.shape[-1]).mean(0)

    return Strategy(f"thompson-gaussian:{noise_std:g}", _init(params), select, sample_average_update, probs,
                    batch_select=batch_select, probs_use_time=False, probs_sampled=True)


def optimistic(q0: float = 5.0, alpha: float | None = 0.1) -> Strategy:
    """Greedy from optimistic initial values q0, step size alpha (None: sample averages)."""
    q0 = check_finite(q0, "the optimistic initial value q0")
    if alpha is not None:
        alpha = check_finite(alpha, "the step size alpha", 0.0, 1.0)
    params = _params(q0=q0) if alpha is None else _params(q0=q0, alpha=alpha)
    return _greedy_strategy(f"optimistic:{q0:g}", params, lambda state, t: state.values, initial_value=q0)


def sliding_window_ucb(window: int = 1000, c: float = math.sqrt(2.0)) -> Strategy:
    """UCB on the last `window` pulls: Q_W + c sqrt(ln min(t, W) / N_W) (Garivier & Moulines 2011)."""
    window = check_count(window, "the sliding window (pulls)", hint="e.g. sw-ucb:1000")
    c = check_finite(c, "the UCB exploration constant c", least=0.0)

    def index(state, t):
        horizon = jnp.minimum(jnp.asarray(t, jnp.float32), float(window))
        bonus = state.params["c"] * jnp.sqrt(jnp.log(jnp.maximum(horizon, 1.0)) / jnp.maximum(state.counts, 1e-12))
        return _untried_first(state.means() + bonus, state.counts > 0.5)

    return _greedy_strategy(f"sw-ucb:{window}", _params(c=c), index, update=window_update, window=window)


def _check_unit(name, value):
    check_finite(value, name, 0.0, 1.0)


def _check_beta_prior(prior_alpha, prior_beta) -> tuple[float, float]:
    return (check_finite(prior_alpha, "the Beta prior's alpha", least=0.0, strict=True),
            check_finite(prior_beta, "the Beta prior's beta", least=0.0, strict=True))


# -- the CLI spelling ----------------------------------------------------------------------------
def _whole(value):
    """A whole number as an int; anything else (2.5, inf) as it is, for the constructor to refuse."""
    return int(value) if float(value).is_integer() else value


# name -> (constructor, default parameter or None when it takes none, parameter converter)
REGISTRY: dict[str, tuple[Callable, float | None, Callable]] = {
    "random": (random, None, float),
    "greedy": (greedy, None, float),
    "epsilon-greedy": (epsilon_greedy, 0.1, float),
    "epsilon-decay": (lambda d: epsilon_greedy(1.0, decay=d), 0.999, float),
    "softmax": (softmax, 0.1, float),
    "ucb": (ucb, 2.0, float),
    "ucb1": (ucb1, None, float),
    "kl-ucb": (kl_ucb, 0.0, float),
    "bayes-ucb": (bayes_ucb, 0.0, float),
    "thompson": (thompson, None, float),
    "thompson-gaussian": (thompson_gaussian, 1.0, float),
    "optimistic": (optimistic, 5.0, float),
    "sw-ucb": (sliding_window_ucb, 1000, _whole),
    "discounted-thompson": (discounted_thompson, 0.99, float),
}
ALIASES = {"eps-greedy": "epsilon-greedy", "egreedy": "epsilon-greedy", "boltzmann": "softmax",
           "ts": "thompson", "thompson-sampling": "thompson", "sliding-window-ucb": "sw-ucb",
           "klucb": "kl-ucb", "bayesucb": "bayes-ucb", "gaussian-thompson": "thompson-gaussian"}


def known() -> str:
    """The strategy names, comma-separated, for error messages and help."""
    return ", ".join(REGISTRY)


def parse(spec: str) -> Strategy:
    """A strategy from its CLI spelling `name[:param]`, e.g. "epsilon-greedy:0.1", "ucb:2", "thompson"."""
    text = spec.strip().lower()
    name, _, param = text.partition(":")
    name = ALIASES.get(name, name)
    if name not in REGISTRY:
        close = difflib.get_close_matches(name, list(REGISTRY) + list(ALIASES), n=1)
        hint = f" (did you mean {ALIASES.get(close[0], close[0])}?)" if close else ""
        raise QlearnError(f"unknown strategy {spec!r}{hint}; known strategies are {known()}.")
    constructor, default, convert = REGISTRY[name]
    if default is None:
        if param:
            raise QlearnError(f"strategy {name} takes no parameter, got {spec!r}.")
        return constructor()
    try:
        value = convert(float(param)) if param else default
    except ValueError:
        raise QlearnError(f"strategy parameter in {spec!r} is not a number; e.g. {name}:{default:g}.") from None
    return dataclasses.replace(constructor(value), name=spec.strip())
