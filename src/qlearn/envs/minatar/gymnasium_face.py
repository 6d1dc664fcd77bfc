"""`to_gymnasium`'s face of a MinAtar game: the `minatar` package's own Gymnasium env (`qlearn[minatar]`).

The package registers `MinAtar/<Game>-v1` once `minatar.gym.register_envs()` runs; the env is made
with the native game's sticky actions, difficulty ramp and time limit, so a saved policy plays
the same game on it (`qlearn.load(run).act`, `qlearn watch`).
"""

from __future__ import annotations

import gymnasium
import numpy as np

from qlearn.errors import QlearnError
from qlearn.extras import pip_command


def minatar_gymnasium(env, params=None, render_mode: str | None = None, seed: int | None = None) -> gymnasium.Env:
    """The `minatar` package's Gymnasium env for the native MinAtar game `env`."""
    if params is not None:
        raise QlearnError(f"to_gymnasium({env!r}) runs the minatar package's {env.spec.id}, which cannot take params; "
                          "leave params out.")
    try:
        import minatar.gym as minatar_gym
    except ImportError:
        raise QlearnError(f"{env.spec.id} as a Gymnasium env is the minatar package's, which is not installed "
                          f"(qlearn trains on its own port without it); {pip_command('minatar')}.") from None
    if env.spec.id not in gymnasium.registry:
        minatar_gym.register_envs()
    render = {} if render_mode is None else {"render_mode": render_mode}
    gym_env = gymnasium.make(env.spec.id, sticky_action_prob=env.sticky_action_prob,
                             difficulty_ramping=env.difficulty_ramping, max_episode_steps=env.spec.max_steps, **render)
    if seed is not None:
        gym_env.unwrapped.seed(seed)
    return PixelFrames(gym_env) if render_mode == "rgb_array" else gym_env


class PixelFrames(gymnasium.Wrapper):
    """minatar's rgb_array frames ([10, 10, 3] floats in [0, 1]) as uint8 pictures, each cell
    `CELL` pixels wide, as GIF and MP4 writers take them."""

    CELL = 16

    def render(self):
        frame = np.asarray(self.env.render(), np.float64)
        pixels = np.round(np.clip(frame, 0.0, 1.0) * 255).astype(np.uint8)
        return pixels.repeat(self.CELL, axis=0).repeat(self.CELL, axis=1)
