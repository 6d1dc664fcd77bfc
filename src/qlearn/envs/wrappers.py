"""Pure functional wrappers: envs around envs, with the same protocol and the same state.

- `discretize(env, bins)`: a Box observation becomes one state index, so the tabular agents
  (Q-learning, SARSA, ...) train on CartPole unchanged.
- `discrete_actions(env, n)`: a continuous action space becomes `n` evenly spaced levels
  (Pendulum's torque), so a Q-table or Q-network can choose among them.
- `normalize_observation(env, mean, std)`: observations shifted and scaled by fixed statistics,
  given or estimated with `observation_stats`.

A wrapper changes the spec and one method (`observe` or `step_env`) and hands everything else to
the env inside; its state is that env's state, so it is as jit-able and vmappable as the env.
`discretize` and `discrete_actions` also take a Gymnasium env (a `HostEnv`): it gets the same bins
and levels (`qlearn.envs.binning`) as Gymnasium wrappers (`qlearn.envs.host_wrappers`).
"""

from __future__ import annotations

import dataclasses
import numbers

import jax
import jax.numpy as jnp
import numpy as np

import qlearn.envs.host_wrappers as host_wrappers
from qlearn.envs.binning import action_levels, bin_indices, box_dims, observation_bins, per_dim, row_major_strides
from qlearn.envs.core import EnvSpec, NativeEnv
from qlearn.errors import QlearnError


class Wrapper(NativeEnv):
    """An env that hands reset, dynamics, observation and info to `env`; subclasses override one."""

    def __init__(self, env: NativeEnv, spec: EnvSpec):
        self.env = env
        self.spec = spec
        self.noise_size = env.noise_size
        self.penalty_rewards = env.penalty_rewards

    @property
    def default_params(self):
        """The wrapped env's params."""
        return self.env.default_params

    def reset_env(self, noise: jax.Array, params):
        """The wrapped env's start state."""
        return self.env.reset_env(noise, params)

    def step_env(self, noise: jax.Array, state, action, params):
        """The wrapped env's dynamics."""
        return self.env.step_env(noise, state, action, params)

    def observe(self, state):
        """The wrapped env's observation."""
        return self.env.observe(state)

    def is_penalty(self, reward: jax.Array) -> jax.Array:
        """The wrapped env's penalty rule."""
        return self.env.is_penalty(reward)

    def info_for(self, state) -> dict:
        """The wrapped env's extra info."""
        return self.env.info_for(state)

    def observation(self, obs):
        """What this wrapper makes of the inner env's observation `obs` (a plain Gymnasium
        observation too: `qlearn.load(run).act` feeds Gymnasium's env through it)."""
        return obs

    def action(self, action):
        """The inner env's action for this wrapper's `action`."""
        return action

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.env!r})"


def _check_native(env, name: str) -> None:
    """A QlearnError unless `env` is a native env (or a wrapper of one)."""
    if not isinstance(env, NativeEnv):
        hint = " (discretize and discrete_actions also take a Gymnasium env made with qlearn.make)"
        raise QlearnError(f"{name} got {env!r}; it wraps a native env such as qlearn.make('CartPole-v1'){hint}.")


def _box_dims(env: NativeEnv, name: str) -> int:
    """The length of `env`'s 1-D Box observation, else a QlearnError."""
    _check_native(env, name)
    return box_dims(env.spec, name)


class Discretize(Wrapper):
    """Box observations as one int32 state index (see `discretize`).

    Attributes:
        bins: [d] int64 bins per dimension; low, high: [d] float64 bounds of the bins.
    """

    def __init__(self, env: NativeEnv, bins, low=None, high=None):
        _check_native(env, "discretize")
        self.bins, self.low, self.high = observation_bins(env.spec, bins, low, high)
        n_states = int(np.prod(self.bins))
        spec = dataclasses.replace(env.spec, n_states=n_states, obs_shape=(), obs_low=None, obs_high=None)
        super().__init__(env, spec)
        self._strides = row_major_strides(self.bins)

    def bin_indices(self, obs: jax.Array) -> jax.Array:
        """int32 [d] bin of each dimension of `obs` [d]; values outside [low, high] go to the end bins."""
        return bin_indices(obs, self.bins, self.low, self.high, xp=jnp)

    def observe(self, state) -> jax.Array:
        """int32 scalar state index in [0, prod(bins)) of the wrapped env's observation."""
        return self.observation(self.env.observe(state))

    def observation(self, obs):
        """int32 state index of a [d] observation."""
        return jnp.sum(self.bin_indices(jnp.asarray(obs, jnp.float32)) * self._strides).astype(jnp.int32)

    def wrapper_config(self) -> dict:
        return {"kind": "discretize", "bins": self.bins.tolist(), "low": self.low.tolist(), "high": self.high.tolist()}


def discretize(env: NativeEnv, bins, low=None, high=None) -> Discretize:
    """`env` with each Box observation mapped to one state index, for tabular agents.

    Every dimension is cut into `bins` equal bins between `low` and `high`; values outside go to
    the first or last bin. The index is row-major (`np.ravel_multi_index(bin_indices, bins)`), and
    `spec.n_states == prod(bins)`, `spec.obs_shape == ()`.

    Args:
        env: a native env with 1-D Box observations (`make("CartPole-v1")`).
        bins: bins per dimension: an int for all, or one int per dimension (1 ignores a dimension).
        low, high: the bounds of the bins: a number, or one per dimension; None (or a None entry)
            takes the observation space's bound, which must then be finite (CartPole's velocities
            are not: give them).

    A Gymnasium env (a `HostEnv`, what `make` gives for a non-native id) gets the same bins, as a
    Gymnasium observation wrapper (`qlearn.envs.host_wrappers.discretize`).
    """
    if getattr(env, "is_host", False):
        return host_wrappers.discretize(env, bins, low, high)
    return Discretize(env, bins, low, high)


class DiscreteActions(Wrapper):
    """A continuous-action env driven by action indices (see `discrete_actions`).

    Attributes:
        levels: [n, *action_shape] float32, the action each index stands for.
    """

    def __init__(self, env: NativeEnv, n: int):
        _check_native(env, "discrete_actions")
        spec = env.spec
        self.levels = action_levels(spec, n)
        super().__init__(env, dataclasses.replace(spec, n_actions=len(self.levels), action_shape=(), action_low=None,
                                                  action_high=None))

    def step_env(self, noise: jax.Array, state, action, params):
        """The wrapped env's step on the action level `levels[action]`."""
        return self.env.step_env(noise, state, jnp.asarray(self.levels)[action], params)

    def action(self, action):
        """The action level of index `action`."""
        return self.levels[action]

    def wrapper_config(self) -> dict:
        return {"kind": "discrete_actions", "n": int(self.levels.shape[0])}


def discrete_actions(env: NativeEnv, n: int = 5) -> DiscreteActions:
    """`env` with `n` evenly spaced actions from `spec.action_low` to `spec.action_high`.

    Index i stands for `np.linspace(low, high, n)[i]` (Pendulum, n=5: torques -2, -1, 0, 1, 2),
    and `spec.n_actions == n`. Only a one-dimensional action can be binned (n levels of a
    d-dimensional one would not span it). A Gymnasium env (a `HostEnv`) gets the same levels, as a
    Gymnasium action wrapper (`qlearn.envs.host_wrappers.discrete_actions`).
    """
    if getattr(env, "is_host", False):
        return host_wrappers.discrete_actions(env, n)
    return DiscreteActions(env, n)


class NormalizeObservation(Wrapper):
    """Observations `(obs - mean) / std` with fixed statistics (see `normalize_observation`).

    Attributes:
        mean, std: float32 arrays of the observation's shape.
    """

    def __init__(self, env: NativeEnv, mean, std):
        dims = _box_dims(env, "normalize_observation")
        self.mean = per_dim("mean", mean, dims, None).astype(np.float32)
        self.std = per_dim("std", std, dims, None).astype(np.float32)
        if not (np.isfinite(self.mean).all() and np.isfinite(self.std).all() and (self.std > 0).all()):
            raise QlearnError(f"normalize_observation got mean={mean!r} and std={std!r}; give {dims} finite means "
                              "and positive stds, or estimate them with wrappers.observation_stats(env, key).")
        low, high = (None if b is None else tuple(((np.asarray(b) - self.mean) / self.std).tolist())
                     for b in (env.spec.obs_low, env.spec.obs_high))
        super().__init__(env, dataclasses.replace(env.spec, obs_low=low, obs_high=high))

    def observe(self, state) -> jax.Array:
        """float32 [d]: the wrapped env's observation, standardized."""
        return self.observation(self.env.observe(state))

    def observation(self, obs):
        return ((jnp.asarray(obs, jnp.float32) - self.mean) / self.std).astype(jnp.float32)

    def wrapper_config(self) -> dict:
        return {"kind": "normalize_observation", "mean": self.mean.tolist(), "std": self.std.tolist()}


def normalize_observation(env: NativeEnv, mean, std) -> NormalizeObservation:
    """`env` with observations `(obs - mean) / std`.

    Args:
        env: a native env with 1-D Box observations.
        mean, std: [d] (or a number for all dimensions); std > 0. `observation_stats` estimates
            them from random play.
    """
    return NormalizeObservation(env, mean, std)


def observation_stats(env: NativeEnv, key: jax.Array, steps: int = 10_000, params=None):
    """Mean and std ([d] float32 numpy arrays) of the observations of `steps` uniformly random steps.

    Episodes reset themselves; a dimension that never varies gets std 1, so dividing by it is safe.
    """
    spec = env.spec
    params = env.default_params if params is None else params
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 2:
        raise QlearnError(f"steps={steps!r} is not allowed; give at least 2 steps, e.g. steps=10_000.")

    def random_action(key):
        if spec.n_actions:
            return jax.random.randint(key, (), 0, spec.n_actions)
        return jax.random.uniform(key, spec.action_shape, minval=jnp.asarray(spec.action_low),
                                  maxval=jnp.asarray(spec.action_high))

    @jax.jit
    def play(key):
        reset_key, key = jax.random.split(key)
        obs, state = env.reset(reset_key, params)

        def body(state, key):
            action_key, step_key = jax.random.split(key)
            obs, state, *_ = env.step(step_key, state, random_action(action_key), params)
            return state, obs

        return jnp.concatenate([obs[None], jax.lax.scan(body, state, jax.random.split(key, steps - 1))[1]])

    observations = np.asarray(play(key), np.float64)
    std = observations.std(axis=0)
    return observations.mean(axis=0).astype(np.float32), np.where(std > 0, std, 1.0).astype(np.float32)


# Bin bounds for the unbounded dimensions of the classic-control observations (the command line's
# `--discretize` uses them; the API asks for them): CartPole's cart and pole velocities rarely
# leave these ranges while the pole is up.
SUGGESTED_BOUNDS = {
    "CartPole-v1": ([-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]),
}
WRAPPERS = {"discretize": discretize, "discrete_actions": discrete_actions,
            "normalize_observation": normalize_observation}


def from_config(env: NativeEnv, config: dict):
    """`env` wrapped as a wrapper's `wrapper_config()` (a run's record) describes."""
    options = dict(config)
    kind = options.pop("kind", None)
    if kind not in WRAPPERS:
        raise QlearnError(f"Unknown wrapper {kind!r}; known wrappers are {', '.join(WRAPPERS)}.")
    if kind == "discretize" and options.get("low") is None and env.spec.id in SUGGESTED_BOUNDS:
        options["low"], options["high"] = SUGGESTED_BOUNDS[env.spec.id]
    return WRAPPERS[kind](env, **options)


def gymnasium_observation(env, obs):
    """A plain Gymnasium observation of the innermost env as `env` (wrappers and all) observes it
    (a host env's through its own layers: `HostEnv.observation`)."""
    if isinstance(env, Wrapper):
        return env.observation(gymnasium_observation(env.env, obs))
    if getattr(env, "is_host", False):
        return env.observation(obs)
    return obs


def gymnasium_action(env, action):
    """`env`'s action (wrappers and all) as the innermost env, hence Gymnasium's, takes it."""
    while isinstance(env, Wrapper):
        action = env.action(action)
        env = env.env
    if getattr(env, "is_host", False):
        return env.action(action)
    return action
