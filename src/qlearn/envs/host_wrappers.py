"""The wrappers of `qlearn.envs.wrappers` for Gymnasium envs (host envs), with the native meaning.

- `discretize(host_env, bins)`: Box observations as one state index (`--discretize` on any
  Gymnasium env with 1-D Box observations).
- `discrete_actions(host_env, n)`: a one-dimensional Box action as `n` evenly spaced levels
  (`--discrete-actions` on MountainCarContinuous-v0).
- `TupleIndex`: a Tuple of Discrete observations (Blackjack's (sum, dealer card, usable ace)) as
  one state index, which every `HostEnv` applies by itself, so a Q-table indexes it.

Each is a `gymnasium.ObservationWrapper` or `ActionWrapper` around the Gymnasium env, so the host
loops step them as any Gymnasium env. Gymnasium 1.4 has `DiscretizeObservation` and
`DiscretizeAction`, with another meaning: its action levels are bin centres (5 levels on [-1, 1]
are -0.8 ... 0.8, where the native wrapper's are -1 ... 1) and its bins take no bounds of one's
own for unbounded dimensions (CartPole's velocities); `qlearn.envs.binning` gives both kinds of env
the same bins and levels instead.
"""

from __future__ import annotations

import functools

import gymnasium
import numpy as np
from gymnasium import spaces

from qlearn.envs.binning import action_levels, bin_indices, observation_bins, row_major_strides


class DiscretizedObservations(gymnasium.ObservationWrapper):
    """Box observations as one int state index in [0, prod(bins)) (see `discretize`).

    Attributes:
        bins: [d] int64 bins per dimension; low, high: [d] float64 bounds of the bins.
    """

    def __init__(self, env: gymnasium.Env, bins: np.ndarray, low: np.ndarray, high: np.ndarray):
        super().__init__(env)
        self.bins, self.low, self.high = bins, low, high
        self._strides = row_major_strides(bins)
        self.observation_space = spaces.Discrete(int(np.prod(bins)))

    def observation(self, observation) -> int:
        """The state index of a [d] observation (row-major over the bins, as the native wrapper)."""
        index = bin_indices(np.asarray(observation, np.float32), self.bins, self.low, self.high)
        return int(np.sum(index * self._strides))

    def wrapper_config(self) -> dict:
        return {"kind": "discretize", "bins": self.bins.tolist(), "low": self.low.tolist(), "high": self.high.tolist()}


class ActionLevels(gymnasium.ActionWrapper):
    """A continuous action driven by the indices of `levels` [n, *action_shape] (see `discrete_actions`)."""

    def __init__(self, env: gymnasium.Env, levels: np.ndarray):
        super().__init__(env)
        self.levels = levels
        self.action_space = spaces.Discrete(len(levels))

    def action(self, action) -> np.ndarray:
        """The action level of index `action`, in the inner action space's dtype."""
        return self.levels[int(action)].astype(self.env.action_space.dtype)

    def wrapper_config(self) -> dict:
        return {"kind": "discrete_actions", "n": int(len(self.levels))}


def is_discrete_tuple(space: spaces.Space) -> bool:
    """Whether `space` is a Tuple of Discrete spaces (which `TupleIndex` makes one index)."""
    return isinstance(space, spaces.Tuple) and all(isinstance(part, spaces.Discrete) for part in space.spaces)


class TupleIndex(gymnasium.ObservationWrapper):
    """A Tuple of Discrete observations as one int index in [0, prod(n_i)): the mixed-radix number
    `np.ravel_multi_index(obs - starts, sizes)` (Blackjack-v1: 32 x 11 x 2 = 704 states)."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        parts = env.observation_space.spaces
        self.sizes = tuple(int(part.n) for part in parts)
        self.starts = np.asarray([int(part.start) for part in parts], np.int64)
        self.observation_space = spaces.Discrete(int(np.prod(self.sizes)))

    def observation(self, observation) -> int:
        return int(np.ravel_multi_index(tuple(np.asarray(observation, np.int64) - self.starts), self.sizes))


def qlearn_layers(env: gymnasium.Env) -> list[gymnasium.Wrapper]:
    """The wrappers of this module around `env`, innermost first."""
    layers = []
    while isinstance(env, gymnasium.Wrapper):
        if isinstance(env, (DiscretizedObservations, ActionLevels, TupleIndex)):
            layers.insert(0, env)
        env = env.env
    return layers


def discretize(env, bins, low=None, high=None):
    """The host env `env` with its Box observations binned as `qlearn.envs.wrappers.discretize` bins
    a native env's (same arguments, same state indices)."""
    bins, low, high = observation_bins(env.spec, bins, low, high)
    return env.wrapped(functools.partial(DiscretizedObservations, bins=bins, low=low, high=high))


def discrete_actions(env, n: int = 5):
    """The host env `env` driven by `n` evenly spaced levels of its one-dimensional Box action, as
    `qlearn.envs.wrappers.discrete_actions` drives a native env."""
    return env.wrapped(functools.partial(ActionLevels, levels=action_levels(env.spec, n)))
