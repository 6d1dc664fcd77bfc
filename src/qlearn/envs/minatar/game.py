"""What every MinAtar game shares: the action letters, sticky actions, the params and the spec.

The `minatar` package's `Environment.act(a)` draws one uniform first: below
`sticky_action_prob` (0.1) the previous action is repeated instead of `a`. Its Gymnasium ids
`MinAtar/<Game>-v1` play the game's minimal action set (`-v0`: all six letters); qlearn uses the
`-v1` ids. `last_action` is kept as a letter index of the full set (0 'n' at every reset), as the
package keeps it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.envs._checks import check_flag, check_max_steps, check_probability
from qlearn.envs.core import EnvSpec, NativeEnv, time_limit

# The package's `action_map`: no-op, left, up, right, down, fire.
ACTION_LETTERS = ("n", "l", "u", "r", "d", "f")
STICKY_ACTION_PROB = 0.1
GRID = 10


@struct.dataclass
class MinAtarParams:
    """sticky_action_prob: float scalar; ramping: bool scalar (the difficulty ramp on); max_steps: int32."""

    sticky_action_prob: jax.Array
    ramping: jax.Array
    max_steps: jax.Array


def letter(name: str) -> int:
    """The full-set index of action letter `name` ('n', 'l', 'u', 'r', 'd', 'f')."""
    return ACTION_LETTERS.index(name)


class MinAtarGame(NativeEnv):
    """A MinAtar game with sticky actions, the minimal action set and a time limit.

    Subclasses give `game_id` (the `-v1` id), `minimal_actions` (letters), `channels`,
    `step_noise` (the uniforms a step of the game draws after the sticky one), `reset_noise`,
    `reset_game(noise, params)`, `step_game(noise, state, letter, params)` -> `(state, reward,
    terminated)` and `observe`. A step's noise is `[sticky, game step's..., reset's...]`.
    """

    game_id: str
    minimal_actions: tuple[str, ...]
    channels: tuple[str, ...]
    step_noise: int = 0
    reset_noise: int = 0

    def __init__(self, sticky_action_prob: float = STICKY_ACTION_PROB, difficulty_ramping: bool = True,
                 max_episode_steps: int | None = None):
        self.sticky_action_prob = check_probability("sticky_action_prob", sticky_action_prob)
        self.difficulty_ramping = check_flag("difficulty_ramping", difficulty_ramping)
        max_steps = check_max_steps(max_episode_steps)
        self.noise_size = 1 + self.step_noise + self.reset_noise
        self.action_set = jnp.asarray([letter(name) for name in self.minimal_actions], jnp.int32)
        self.spec = EnvSpec(self.game_id, len(self.minimal_actions), obs_shape=(GRID, GRID, len(self.channels)),
                            max_steps=max_steps)

    @property
    def default_params(self) -> MinAtarParams:
        return MinAtarParams(sticky_action_prob=jnp.float32(self.sticky_action_prob),
                             ramping=jnp.asarray(self.difficulty_ramping), max_steps=time_limit(self.spec.max_steps))

    def reset_env(self, noise: jax.Array, params: MinAtarParams):
        """A start state from the reset uniforms (the last `reset_noise` of `noise`)."""
        return self.reset_game(noise[self.noise_size - self.reset_noise:], params)

    def step_env(self, noise: jax.Array, state, action, params: MinAtarParams):
        """Sticky action on `noise[0]`, then one step of the game: `(state, reward, terminated, success)`."""
        chosen = self.action_set[action]
        played = jnp.where(noise[0] < params.sticky_action_prob, state.last_action, chosen)
        game_noise = noise[1:1 + self.step_noise]
        next_state, reward, terminated = self.step_game(game_noise, state.replace(last_action=played), played, params)
        return next_state, jnp.asarray(reward, jnp.float32), terminated, jnp.bool_(False)

    def reset_game(self, noise: jax.Array, params: MinAtarParams):
        raise NotImplementedError

    def step_game(self, noise: jax.Array, state, action, params: MinAtarParams):
        raise NotImplementedError
