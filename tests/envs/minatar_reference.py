"""The `minatar` package stepped beside qlearn's MinAtar games on the same random outcomes.

minatar draws from one `numpy.random.RandomState` shared by `Environment` (the sticky action's
`rand()`) and the game (spawns, reset sides). `ScriptedRandom` stands in for it and hands out the
uniforms qlearn's step consumed, each mapped the way qlearn's game maps it (`choice(n)` and
`randint(low, high)`: low + floor((high - low) u); `rand()`: u), so both sides see the same
outcomes. A game that draws only when something happens (a spawn, a crossing) takes its uniforms
in order from the front of the step's, as qlearn's step reads them.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np


class ScriptedRandom:
    """The RandomState methods minatar's games call, answered from a queue of uniforms."""

    def __init__(self):
        self.queue: list[float] = []

    def feed(self, uniforms) -> None:
        self.queue = [float(u) for u in uniforms]

    def _next(self) -> float:
        return self.queue.pop(0)

    def rand(self, size=None):
        if size is None:
            return self._next()
        return np.asarray([self._next() for _ in range(size)])

    def choice(self, options):
        n = options if isinstance(options, int) else len(options)
        index = math.floor(self._next() * n)
        return index if isinstance(options, int) else options[index]

    def randint(self, low, high=None, size=None):
        low, high = (0, low) if high is None else (low, high)
        if size is None:
            return low + math.floor(self._next() * (high - low))
        return np.asarray([low + math.floor(self._next() * (high - low)) for _ in range(size)])

    def all_used(self) -> bool:
        return not self.queue


def reference(game: str, sticky_action_prob: float = 0.1, difficulty_ramping: bool = True):
    """minatar's `Environment` for `game` ('breakout', ...) on a `ScriptedRandom`."""
    from minatar import Environment

    ref = Environment(game, sticky_action_prob=sticky_action_prob, difficulty_ramping=difficulty_ramping)
    scripted = ScriptedRandom()
    ref.random = scripted
    ref.env.random = scripted
    return ref, scripted


def qlearn_rollout(env, noise: np.ndarray, actions: np.ndarray):
    """Step `env` from its reset on noise[0] through `actions` [T] on noise[1:] [T, noise_size]:
    the first observation and per step (obs, final_observation, reward, terminated, truncated)."""
    params = env.default_params
    first_obs, state = env.reset_with_noise(jnp.asarray(noise[0]), params)

    def one(state, xs):
        u, a = xs
        obs, state, reward, terminated, truncated, info = env.step_with_noise(u, state, a, params)
        return state, (obs, info["final_observation"], reward, terminated, truncated)

    _, steps = jax.lax.scan(one, state, (jnp.asarray(noise[1:]), jnp.asarray(actions)))
    return np.asarray(first_obs), jax.tree.map(np.asarray, steps)
