"""The Gymnasium bridge, both ways.

- `HostEnv` wraps any `gymnasium.Env` for host-side loops (Blackjack, CartPole, ...), with an
  `EnvSpec` read off its spaces.
- `NativeGymnasiumEnv` (what `qlearn.envs.registry.to_gymnasium(env)` gives for a tabular env) is a
  native env as a real `gymnasium.Env`: the compiled native
  step runs on the host, the auto-reset is hidden (Gymnasium's single-env semantics) and rendering
  is done by Gymnasium's own env class of the same id. A classic-control env (CartPole, ...) is
  given back as Gymnasium's own env of the same id and kwargs, which the parity tests show it
  equals step for step.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

import qlearn.envs.host_wrappers as host_wrappers
from qlearn.envs.core import EnvSpec, NativeEnv, TabularEnv
from qlearn.errors import QlearnError


def _bounds(values) -> tuple[float, ...]:
    return tuple(float(v) for v in np.ravel(values))


def spec_from_gymnasium(env: gymnasium.Env) -> EnvSpec:
    """An `EnvSpec` for a Gymnasium env, read off its spaces and its registered spec.

    Discrete observations give `n_states`; Box (and other shaped) observations give `obs_shape`
    (a Box its `obs_low` / `obs_high` too); a Tuple of spaces gives `obs_shape == (len(tuple),)`.
    Discrete actions give `n_actions`; a Box of actions gives `n_actions=None` and its
    `action_shape`, `action_low`, `action_high`, as a native env's continuous actions do; any
    other action space `n_actions=None` and `action_shape=()`.
    """
    registered = env.spec
    obs_space, action_space = env.observation_space, env.action_space
    n_states, obs_shape, obs_low, obs_high = None, (), None, None
    if isinstance(obs_space, spaces.Discrete):
        n_states = int(obs_space.n)
    elif isinstance(obs_space, spaces.Tuple):
        obs_shape = (len(obs_space.spaces),)
    elif obs_space.shape is not None:
        obs_shape = tuple(obs_space.shape)
        if isinstance(obs_space, spaces.Box):
            obs_low, obs_high = _bounds(obs_space.low), _bounds(obs_space.high)
    n_actions, action_shape, action_low, action_high = None, (), None, None
    if isinstance(action_space, spaces.Discrete):
        n_actions = int(action_space.n)
    elif isinstance(action_space, spaces.Box):
        action_shape = tuple(action_space.shape)
        action_low, action_high = _bounds(action_space.low), _bounds(action_space.high)
    return EnvSpec(
        id=registered.id if registered is not None else type(env.unwrapped).__name__,
        n_actions=n_actions,
        n_states=n_states,
        obs_shape=obs_shape,
        max_steps=registered.max_episode_steps if registered is not None else None,
        reward_threshold=registered.reward_threshold if registered is not None else None,
        kwargs=dict(registered.kwargs) if registered is not None else {},
        obs_low=obs_low,
        obs_high=obs_high,
        action_shape=action_shape,
        action_low=action_low,
        action_high=action_high,
    )


def check_observation_space(env: gymnasium.Env) -> None:
    """Refuse, in one sentence, observations that are not one array: a Dict (the goal-based tasks
    of Gymnasium-Robotics: observation, achieved_goal, desired_goal) or another space without a
    shape. A Tuple of Discrete spaces (Blackjack) is made one index before this check."""
    space = env.observation_space
    if isinstance(space, (spaces.Discrete, spaces.Tuple)) or space.shape is not None:
        return
    name = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
    if isinstance(space, spaces.Dict):
        raise QlearnError(f"{name}'s observations are a Dict of {', '.join(map(str, space.spaces))}; qlearn's "
                          "agents take one array, so flatten them first: "
                          "qlearn.make(gymnasium.wrappers.FlattenObservation(env)).")
    raise QlearnError(f"{name}'s observation space {space} has no fixed shape; qlearn's agents take Discrete, "
                      "Box or Tuple-of-Discrete observations, so wrap it into one of those first.")


class HostEnv:
    """Any `gymnasium.Env`, stepped on the host by the training loop's host path.

    A Tuple of Discrete observations is made one state index (`host_wrappers.TupleIndex`), so a
    Q-table indexes Blackjack; `--discretize` and `--discrete-actions` add layers of
    `qlearn.envs.host_wrappers` (`wrapped`). `observation` and `action` carry a plain Gymnasium
    observation and an agent's action through those layers, as `qlearn.load(run).act` needs.

    Args:
        env: the Gymnasium env.
        layers: `layer(gymnasium_env) -> wrapped env` functions, innermost first (`wrapped` adds one).

    Attributes:
        base: the Gymnasium env as given (with the wrappers `gymnasium.make` added).
        env: `base` inside qlearn's layers: the env the host loops step (each lane steps a copy
            of `base` inside the same layers, `wrap`).
        spec: the `EnvSpec` read off `env`'s spaces.
    """

    # The training loop and evaluation step host envs from Python instead of compiling them.
    is_host = True

    def __init__(self, env: gymnasium.Env, layers: tuple = ()):
        if not isinstance(env, gymnasium.Env):
            raise QlearnError(f"HostEnv got {type(env).__name__}; give a gymnasium.Env, e.g. gymnasium.make('CartPole-v1').")
        self.base = env
        self.layers = tuple(layers)
        self.env = self.wrap(env)
        check_observation_space(self.env)
        self.spec = spec_from_gymnasium(self.env)

    def wrap(self, env: gymnasium.Env) -> gymnasium.Env:
        """`env` (this env's `base` or a copy of it) inside this env's qlearn layers."""
        if host_wrappers.is_discrete_tuple(env.observation_space):
            env = host_wrappers.TupleIndex(env)
        for layer in self.layers:
            env = layer(env)
        return env

    def wrapped(self, layer) -> "HostEnv":
        """This env with one more layer (`layer(gymnasium_env) -> wrapped env`) around it."""
        return HostEnv(self.base, (*self.layers, layer))

    def wrapper_configs(self) -> list[dict]:
        """The configs of the `--discretize` / `--discrete-actions` layers, innermost first (a run's record)."""
        return [layer.wrapper_config() for layer in host_wrappers.qlearn_layers(self.env) if hasattr(layer, "wrapper_config")]

    def observation(self, obs):
        """A plain Gymnasium observation of `base` as this env's agents see it."""
        for layer in host_wrappers.qlearn_layers(self.env):
            if isinstance(layer, gymnasium.ObservationWrapper):
                obs = layer.observation(obs)
        return obs

    def action(self, action):
        """An agent's action as `base` takes it."""
        for layer in reversed(host_wrappers.qlearn_layers(self.env)):
            if isinstance(layer, gymnasium.ActionWrapper):
                action = layer.action(action)
        return action

    @property
    def action_space(self) -> spaces.Space:
        """The Gymnasium action space (use it when `spec.n_actions` is None: not Discrete)."""
        return self.env.action_space

    @property
    def observation_space(self) -> spaces.Space:
        """The Gymnasium observation space."""
        return self.env.observation_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        """`(obs, info)` of a new episode, as `gymnasium.Env.reset`."""
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        """`(obs, reward, terminated, truncated, info)`, as `gymnasium.Env.step`."""
        return self.env.step(action)

    def close(self) -> None:
        """Close the Gymnasium env."""
        self.env.close()

    def __repr__(self) -> str:
        return f"HostEnv({self.spec.id!r})"


def _to_host(value) -> Any:
    """A JAX scalar as a Python scalar, an array as a numpy array."""
    array = np.asarray(value)
    return array.item() if array.ndim == 0 else array


def _compiled(env: TabularEnv) -> dict:
    """The env's jitted reset / step / info functions, compiled once per env object."""
    fns = env.__dict__.get("_host_functions")
    if fns is None:
        fns = {
            "reset": jax.jit(env.reset_with_noise),
            "step": jax.jit(env.step_with_noise),
            "info": jax.jit(env.info_for),
        }
        env.__dict__["_host_functions"] = fns
    return fns


class NativeGymnasiumEnv(gymnasium.Env):
    """A native tabular env as a `gymnasium.Env` (see `to_gymnasium`)."""

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, env: TabularEnv, params=None, render_mode: str | None = None, seed: int | None = None):
        if not isinstance(env, TabularEnv):
            hint = " it already is one: use its .env" if isinstance(env, HostEnv) else ""
            if isinstance(env, NativeEnv):
                hint = " (a wrapped env has no Gymnasium twin: wrap Gymnasium's own env with gymnasium.wrappers instead)"
            raise QlearnError(f"to_gymnasium got {env!r}; it takes a native env such as make('Taxi-v4') or make('CartPole-v1'){hint}.")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise QlearnError(f"render_mode={render_mode!r} is not supported; use None, 'ansi' or 'rgb_array'.")
        self.native = env
        self.params = env.default_params if params is None else params
        self.observation_space = spaces.Discrete(env.spec.n_states)
        self.action_space = spaces.Discrete(env.spec.n_actions)
        self.render_mode = render_mode
        self._functions = _compiled(env)
        self._state = None
        self._obs: int | None = None
        self._last_action: int | None = None
        self._episode_over = False
        self._renderer = None
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        # A spec whose entry point rebuilds this bridge, so `env.spec.make(render_mode=...)` (which
        # check_env uses) works; the time limit is the native env's own, hence no TimeLimit here.
        self.spec = gymnasium.envs.registration.EnvSpec(
            id=env.spec.id,
            entry_point=lambda render_mode=None: NativeGymnasiumEnv(env, self.params, render_mode),
            reward_threshold=env.spec.reward_threshold,
            max_episode_steps=None,
        )

    def _noise(self) -> np.ndarray:
        return self.np_random.random(self.native.noise_size).astype(np.float32)

    def _info(self, state) -> dict:
        return {key: _to_host(value) for key, value in self._functions["info"](state).items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: `(obs, info)`, obs a Python int."""
        super().reset(seed=seed)
        obs, self._state = self._functions["reset"](self._noise(), self.params)
        self._obs, self._last_action, self._episode_over = int(obs), None, False
        if self._renderer is not None and hasattr(self._renderer, "taxi_orientation"):
            self._renderer.taxi_orientation = 0
        return self._obs, self._info(self._state)

    def step(self, action):
        """One step: `(obs, reward, terminated, truncated, info)`; obs is the final one at an end."""
        if self._state is None or self._episode_over:
            raise gymnasium.error.ResetNeeded("Call reset() before step() (at the start and after an episode ends).")
        if not self.action_space.contains(action):
            raise QlearnError(f"action={action!r} is not in {self.action_space}; give an int in [0, {self.action_space.n}).")
        step = self._functions["step"]
        _, new_state, reward, terminated, truncated, info = step(self._noise(), self._state, action, self.params)
        terminated, truncated = bool(terminated), bool(truncated)
        self._last_action = int(action)
        if terminated or truncated:
            # The native step already reset; show the observation the action led to, as Gymnasium.
            self._obs = int(info["final_observation"])
            self._episode_over = True
            extras = self._info(new_state.replace(state=info["final_observation"]))
        else:
            self._obs = int(new_state.state)
            extras = self._info(new_state)
        self._state = new_state
        host_info = {"penalty": bool(info["penalty"]), "success": bool(info["success"]), **extras}
        return self._obs, float(reward), terminated, truncated, host_info

    def render(self):
        """The current state drawn by Gymnasium's own env of the same id (`ansi` or `rgb_array`)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() was called without a render_mode; pass render_mode='ansi' or 'rgb_array' to to_gymnasium.")
            return None
        if self._renderer is None:
            kwargs = {k: v for k, v in self.native.spec.kwargs.items() if k != "max_episode_steps"}
            self._renderer = gymnasium.make(self.native.spec.id, render_mode=self.render_mode, **kwargs).unwrapped
        self._renderer.s = self._obs
        self._renderer.lastaction = self._last_action
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
