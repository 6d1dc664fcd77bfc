"""Bandits with knapsacks: every pull costs money and the run stops when the budget is spent.

Ad a costs `costs[a]` per impression (its price) and is clicked with probability `rates[a]`. A run
shows ads until the next chosen one costs more than what is left. With known prices the best fixed
policy shows only the ad of highest clicks per unit cost, so the oracle earns about
budget * max_a(rate_a / cost_a) clicks; results are reported as clicks per unit of budget.

Budget-blind strategies (any of `strategies`) chase the highest click rate; the budget-aware ones
here rank ads by clicks per cost:

    thompson_per_cost(costs)   argmax theta_a / cost_a with theta_a ~ Beta posterior
    ucb_per_cost(costs, c)     argmax min(1, UCB1 index_a) / cost_a
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.bandits import strategies as strategies_lib
from qlearn.bandits.rates import check_rates
from qlearn.bandits.strategies import Strategy
from qlearn.errors import QlearnError


def check_budget(budget: float, costs: Sequence[float]) -> np.ndarray:
    """Costs as an array; one sentence for a budget <= 0 or a cost <= 0."""
    if not budget > 0:
        raise QlearnError(f"budget must be above 0, got {budget:g}.")
    costs = np.asarray(list(costs), np.float64)
    if (costs <= 0).any():
        raise QlearnError(f"every cost per pull must be above 0, got {costs[costs <= 0][0]:g}.")
    return costs


def thompson_per_cost(costs: Sequence[float]) -> Strategy:
    """Thompson sampling on clicks per cost: argmax_a theta_a / cost_a, theta_a from Beta(1 + S, 1 + F)."""
    base = strategies_lib.thompson()
    inverse_cost = jnp.asarray(1.0 / np.asarray(costs, np.float32))

    def select(state, key, t):
        a, b = strategies_lib._beta_posterior(state)
        theta = strategies_lib._sampling.draw_beta(key, a, b)
        return jnp.argmax(theta * inverse_cost, -1).astype(jnp.int32)

    def probs(state, t, key):
        keys = jax.random.split(key, strategies_lib.PROBS_SAMPLES)
        picks = jax.vmap(lambda k: select(state, k, t))(keys)
        return jax.nn.one_hot(picks, state.counts.shape[-1]).mean(0)

    return Strategy("thompson-per-cost", base.init, select, base.update, probs, batch_select=select,
                    bernoulli_only=True)


def ucb_per_cost(costs: Sequence[float], c: float = float(np.sqrt(2.0))) -> Strategy:
    """UCB on clicks per cost: argmax_a min(1, Q_a + c sqrt(ln t / N_a)) / cost_a, untried arms first."""
    inverse_cost = jnp.asarray(1.0 / np.asarray(costs, np.float32))

    def index(state, t):
        return jnp.minimum(strategies_lib.ucb_index(state, t), 1.0e30) * inverse_cost

    return strategies_lib._greedy_strategy("ucb-per-cost", strategies_lib._params(c=c),
                                           lambda s, t: jnp.where(s.counts > 0, index(s, t), jnp.inf))


@dataclasses.dataclass
class KnapsackResult:
    """Per-run results of a budgeted simulation (R runs).

    Attributes:
        strategy; budget; clicks: [R] clicks collected; spent: [R] money spent; pulls: [R] impressions
        shown; oracle_clicks: budget * max(rate / cost), the expected clicks of the best fixed ad.
    """

    strategy: str
    budget: float
    clicks: np.ndarray
    spent: np.ndarray
    pulls: np.ndarray
    oracle_clicks: float

    @property
    def clicks_per_budget(self) -> float:
        """Mean clicks per unit of budget."""
        return float(self.clicks.mean() / self.budget)


def simulate(rates: Sequence[float], costs: Sequence[float], budget: float, strategy: Strategy, runs: int,
             key) -> KnapsackResult:
    """Show ads until the budget is spent; R runs in one compiled scan of budget / min(cost) steps."""
    rates = check_rates(rates)
    costs = check_budget(budget, costs)
    if len(costs) != len(rates):
        raise QlearnError(f"give one cost per arm: {len(rates)} rates but {len(costs)} costs.")
    max_steps = int(np.floor(budget / costs.min()))
    n_arms = len(rates)
    rates_j, costs_j = jnp.asarray(rates, jnp.float32), jnp.asarray(costs, jnp.float32)

    def program(key):
        states = jax.vmap(lambda _: strategy.init(n_arms))(jnp.arange(runs))
        zeros = jnp.zeros(runs, jnp.float32)

        def step(carry, t):
            states, left, clicks, pulls, active = carry
            select_key, reward_key = jax.random.split(jax.random.fold_in(key, t))
            arm = strategy.select_many(states, select_key, t)
            price = costs_j[arm]
            active = active & (price <= left + 1e-6)  # stop at the first ad the budget cannot pay for
            reward = (jax.random.uniform(reward_key, (runs,)) < rates_j[arm]).astype(jnp.float32)
            updated = jax.vmap(strategy.update)(states, arm, reward)
            states = jax.tree.map(lambda new, old: jnp.where(active.reshape((-1,) + (1,) * (new.ndim - 1)), new, old),
                                  updated, states)
            live = active.astype(jnp.float32)
            return (states, left - live * price, clicks + live * reward, pulls + live, active), None

        carry = (states, jnp.full(runs, budget, jnp.float32), zeros, zeros, jnp.ones(runs, bool))
        (_, left, clicks, pulls, _), _ = jax.lax.scan(step, carry, jnp.arange(max_steps))
        return clicks, budget - left, pulls

    clicks, spent, pulls = jax.jit(program)(key)
    return KnapsackResult(strategy=strategy.name, budget=float(budget), clicks=np.asarray(clicks),
                          spent=np.asarray(spent), pulls=np.asarray(pulls),
                          oracle_clicks=float(budget * np.max(rates / costs)))

