"""Bandit environments: what each arm pays, as pure functions over a small per-run state.

A `Bandit` says how a run's arms are drawn (`reset(key) -> ArmsState`, e.g. the Sutton-Barto
testbed draws fresh means for every run), what a pull pays (`pull_many(states, arms, key, t)` for a
batch of R runs at once) and how the means move between steps (a random walk for non-stationary
arms). `simulate` runs any `Bandit` against any strategy.

    arms.bernoulli([0.10, 0.11, 0.12])       click-through rates (rewards 0 or 1)
    arms.gaussian([0.2, 0.5], std=1.0)       normal rewards around fixed means
    arms.poisson([1.0, 2.0]), arms.exponential([1.0, 2.0])
    arms.sutton_barto(10)                    means ~ N(0, 1) per run, rewards N(mean, 1)
    arms.drifting(arms.bernoulli(...), 0.01) means take a N(0, 0.01^2) random-walk step each pull
    arms.from_table(df)                      replay a DataFrame of rewards, one column per ad
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.bandits import _sampling
from qlearn.bandits.rates import check_rates
from qlearn.errors import QlearnError

KINDS = ("bernoulli", "gaussian", "poisson", "exponential", "table")


# -- reward distributions (pure) -----------------------------------------------------------------
def bernoulli_reward(key, mean):
    """1.0 with probability `mean`, else 0.0 (a click).

    The uniforms come from Philox bits (`_sampling.bits`), not Threefry: inside a simulation's
    scan a Threefry call is a loop of some 80 small kernels on CPU, a sixth of a Thompson step.
    """
    return (_sampling.uniform(key, jnp.shape(mean)) < mean).astype(jnp.float32)


def gaussian_reward(key, mean, std=1.0):
    """N(mean, std^2)."""
    return mean + std * jax.random.normal(key, jnp.shape(mean))


def poisson_reward(key, mean):
    """Poisson(mean) counts (e.g. clicks per page view), as float32."""
    return jax.random.poisson(key, mean, jnp.shape(mean)).astype(jnp.float32)


def exponential_reward(key, mean):
    """Exponential with the given mean (e.g. time on page)."""
    return mean * jax.random.exponential(key, jnp.shape(mean))


@struct.dataclass
class ArmsState:
    """One run's arms.

    Attributes:
        means: [A] float32 expected reward of each arm now.
    """

    means: jax.Array


@dataclasses.dataclass(frozen=True)
class Bandit:
    """A bandit problem. Build one with the functions below.

    Attributes:
        name: for tables and plots.
        n_arms: A.
        kind: "bernoulli", "gaussian", "poisson", "exponential" or "table".
        reset: (key) -> ArmsState, one run's arms.
        std: reward std of Gaussian arms.
        drift: std of the random-walk step of every mean after each pull (0: stationary).
        fixed_means: [A] numpy means shared by every run, or None when reset draws them.
        table: [T, A] float32 rewards replayed row by row (kind "table"), else None.
    """

    name: str
    n_arms: int
    kind: str
    reset: Callable
    std: float = 1.0
    drift: float = 0.0
    fixed_means: np.ndarray | None = None
    table: jax.Array | None = None

    def pull_many(self, states: ArmsState, arms: jax.Array, key: jax.Array, t) -> jax.Array:
        """[R] rewards of pulling arms [R] in R runs at step t."""
        if self.kind == "table":
            return self.table[jnp.asarray(t) % self.table.shape[0]][arms]
        mean = jnp.take_along_axis(states.means, arms[:, None], axis=-1)[:, 0]
        if self.kind == "bernoulli":
            return bernoulli_reward(key, mean)
        if self.kind == "gaussian":
            return gaussian_reward(key, mean, self.std)
        if self.kind == "poisson":
            return poisson_reward(key, mean)
        return exponential_reward(key, mean)

    def evolve(self, states: ArmsState, key: jax.Array) -> ArmsState:
        """The means after one random-walk step (unchanged for stationary arms)."""
        if self.drift == 0.0:
            return states
        means = states.means + self.drift * jax.random.normal(key, states.means.shape)
        if self.kind == "bernoulli":
            means = jnp.clip(means, 0.0, 1.0)
        elif self.kind in ("poisson", "exponential"):
            means = jnp.maximum(means, 0.0)
        return states.replace(means=means)


def _fixed(name, kind, means, **extra) -> Bandit:
    means = np.asarray(means, np.float32)
    state = ArmsState(means=jnp.asarray(means))
    return Bandit(name=name, n_arms=len(means), kind=kind, reset=lambda key: state, fixed_means=means, **extra)


def bernoulli(rates: Sequence[float]) -> Bandit:
    """Arms that click (1) with the given probabilities, else 0."""
    rates = check_rates(rates)
    return _fixed("bernoulli " + ",".join(f"{r:g}" for r in rates), "bernoulli", rates)


def gaussian(means: Sequence[float], std: float = 1.0) -> Bandit:
    """Arms paying N(mean, std^2)."""
    if not std > 0:
        raise QlearnError(f"reward std must be above 0, got {std}.")
    return _fixed("gaussian", "gaussian", means, std=float(std))


def poisson(means: Sequence[float]) -> Bandit:
    """Arms paying Poisson(mean) counts."""
    return _fixed("poisson", "poisson", means)


def exponential(means: Sequence[float]) -> Bandit:
    """Arms paying exponentially distributed amounts with these means."""
    return _fixed("exponential", "exponential", means)


def sutton_barto(n_arms: int = 10, std: float = 1.0) -> Bandit:
    """The 10-armed testbed of Sutton & Barto (2018, section 2.3): a fresh problem every run.

    Each run draws its arm means q*(a) ~ N(0, 1); a pull of arm a pays N(q*(a), std^2).
    """
    def reset(key):
        return ArmsState(means=jax.random.normal(key, (n_arms,)))

    return Bandit(name=f"sutton-barto {n_arms}-armed testbed", n_arms=n_arms, kind="gaussian", reset=reset,
                  std=float(std))


def drifting(base: Bandit, drift: float = 0.01) -> Bandit:
    """`base` with non-stationary means: after every pull each mean takes a N(0, drift^2) step."""
    if drift < 0:
        raise QlearnError(f"drift must be >= 0, got {drift}.")
    return dataclasses.replace(base, name=f"{base.name} drifting {drift:g}", drift=float(drift), fixed_means=None)


def from_table(rewards, columns: Sequence[str] | None = None) -> Bandit:
    """Replay a table of rewards, one column per ad: step t pays row t (mod the rows) of the chosen column.

    This is the book's chapter-7 setup: a pandas DataFrame of simulated clicks, 0 or 1 per ad and
    impression. Pseudo-regret is measured against the column means.

    Args:
        rewards: a pandas DataFrame (or a [T, A] array) of numeric rewards.
        columns: the columns to use (default: all).
    """
    import pandas as pd

    frame = rewards if isinstance(rewards, pd.DataFrame) else pd.DataFrame(np.asarray(rewards))
    if columns is not None:
        missing = [c for c in columns if c not in frame.columns]
        if missing:
            raise QlearnError(f"the reward table has no column {missing[0]!r}; its columns are {list(frame.columns)}.")
        frame = frame[list(columns)]
    values = frame.to_numpy(dtype=np.float32)
    if values.ndim != 2 or values.shape[0] < 1 or values.shape[1] < 2:
        raise QlearnError(f"a reward table needs at least 1 row and 2 columns, got shape {values.shape}.")
    if not np.isfinite(values).all():
        raise QlearnError("the reward table has missing or infinite values; fill or drop them first.")
    means = values.mean(axis=0)
    bandit = _fixed("table " + ",".join(map(str, frame.columns)), "table", means, table=jnp.asarray(values))
    return bandit
