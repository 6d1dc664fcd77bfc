"""Atari as the DQN papers play it (Mnih et al. 2015; Machado et al. 2018), on Gymnasium's own parts.

An ALE id with image observations (`make("ALE/Breakout-v5")`) is made with `frameskip=1` and
trains inside `preprocess`:

1. `gymnasium.wrappers.AtariPreprocessing`: up to 30 no-op starts, each action repeated for 4
   frames with the max of the last two (flicker), 84x84 grayscale, uint8;
2. `LearningSignals` (qlearn's): the reward the agent learns from is its sign, and a lost life is
   terminal for learning only: both go in `info` ("learning_reward", "life_lost"), which the host
   loop puts in the agent's transitions, while the episode, its return and its metrics go on with
   the game's own reward until the game is over;
3. `FrameStack` (qlearn's): the last 4 frames, stacked last ([84, 84, 4] uint8), repeating the
   first frame where the episode is younger, as `gymnasium.wrappers.FrameStackObservation` does
   (padding "reset"), and starting again after a lost life, where the agent's stacks start
   again too: the replay rebuilds stacks from single frames (`qlearn.agents.frame_replay`) and a
   stack there never reaches back across a terminal step.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from qlearn.errors import QlearnError

NOOP_MAX = 30
FRAME_SKIP = 4
SCREEN_SIZE = 84
STACK = 4


def is_image_space(space) -> bool:
    """Whether an observation space is a screen: a uint8 Box of [H, W] or [H, W, C] pixels."""
    return isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) in (2, 3)


def atari_kwargs(env_id: str, kwargs: dict) -> dict:
    """The options an ALE id is made with under the preprocessing: frameskip 1 (the preprocessing
    skips frames itself), the user's other options as given."""
    if kwargs.get("frameskip", 1) != 1:
        raise QlearnError(f"{env_id} gets frameskip={kwargs['frameskip']!r}, but qlearn's Atari preprocessing repeats "
                          f"each action for {FRAME_SKIP} frames itself and needs frameskip=1; leave --env-arg frameskip out.")
    return {**kwargs, "frameskip": 1}


class LearningSignals(gymnasium.Wrapper):
    """Adds what the agent learns from to `info`: "learning_reward", the reward's sign (-1, 0 or
    1), and "life_lost", a life lost on this step before the game's end (ALE's `info["lives"]`)."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        self.lives = 0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.lives = int(info.get("lives", 0))
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        lives = int(info.get("lives", self.lives))
        info = {**info, "learning_reward": float(np.sign(reward)),
                "life_lost": bool(lives < self.lives and not terminated)}
        self.lives = lives
        return obs, reward, terminated, truncated, info


class FrameStack(gymnasium.Wrapper):
    """The last `stack` frames [H, W] as one observation [H, W, stack], newest last; the first
    frame repeated at an episode's start and again after a lost life (`info["life_lost"]`)."""

    def __init__(self, env: gymnasium.Env, stack: int = STACK):
        super().__init__(env)
        shape = env.observation_space.shape
        self.observation_space = spaces.Box(0, 255, (*shape, stack), np.uint8)
        self.frames = np.zeros((*shape, stack), np.uint8)

    def _restart(self, frame) -> np.ndarray:
        self.frames[...] = np.asarray(frame)[..., None]
        return self.frames.copy()

    def reset(self, **kwargs):
        frame, info = self.env.reset(**kwargs)
        return self._restart(frame), info

    def step(self, action):
        frame, reward, terminated, truncated, info = self.env.step(action)
        if info.get("life_lost", False):
            return self._restart(frame), reward, terminated, truncated, info
        self.frames[..., :-1] = self.frames[..., 1:]
        self.frames[..., -1] = frame
        return self.frames.copy(), reward, terminated, truncated, info


def preprocess(env: gymnasium.Env) -> gymnasium.Env:
    """An ALE env made with frameskip 1, as the DQN papers' agents see it (see the module docstring)."""
    try:
        env = gymnasium.wrappers.AtariPreprocessing(env, noop_max=NOOP_MAX, frame_skip=FRAME_SKIP,
                                                    screen_size=SCREEN_SIZE, terminal_on_life_loss=False,
                                                    grayscale_obs=True, scale_obs=False)
    except gymnasium.error.DependencyNotInstalled:
        raise QlearnError("The Atari preprocessing resizes frames with OpenCV, which is not installed; "
                          "pip install 'qlearn[atari]'.") from None
    return FrameStack(LearningSignals(env))
