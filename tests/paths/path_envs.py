"""Tiny Gymnasium envs of the spaces no installed Gymnasium env has without an extra: Discrete
observations that qlearn does not run natively, Box observations on the host path, and a 2-D
Box action (HalfCheetah-style; MuJoCo is not installed). `register()` adds them to Gymnasium's
registry; `qlearn_with_path_envs.py` does so before it runs the `qlearn` command."""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

CORRIDOR, LINE, REACH = "PathCorridor-v0", "PathLine-v0", "PathReach2D-v0"


class _Drawn(gymnasium.Env):
    """An env whose rgb_array frame is a small grey square brightened by its position."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None):
        self.render_mode = render_mode
        self.position = 0.0

    def render(self):
        return np.full((8, 8, 3), int(np.clip(128 + 100 * self.position, 0, 255)), np.uint8)


class Corridor(_Drawn):
    """Five cells in a row, Discrete observations; step right (action 1) to reach cell 4 for reward 1."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self.observation_space, self.action_space = spaces.Discrete(5), spaces.Discrete(2)
        self.cell = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cell = 0
        return self.cell, {}

    def step(self, action):
        self.cell = int(np.clip(self.cell + (1 if action == 1 else -1), 0, 4))
        self.position = self.cell / 4
        return self.cell, float(self.cell == 4), self.cell == 4, False, {}


class Line(_Drawn):
    """A point on [-1, 1] (a Box observation) pushed left or right; reaching 1 ends it with reward 1."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = float(self.np_random.uniform(-0.2, 0.2))
        return np.array([self.position], np.float32), {}

    def step(self, action):
        self.position = float(np.clip(self.position + (0.25 if action == 1 else -0.25), -1.0, 1.0))
        done = self.position >= 1.0
        return np.array([self.position], np.float32), float(done), done, False, {}


class Reach2D(_Drawn):
    """A point in the plane moved by a 2-D Box action (the shape of HalfCheetah's 6-D one)."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode)
        self.observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.point = np.zeros(2, np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.point = np.zeros(2, np.float32)
        return self.point.copy(), {}

    def step(self, action):
        self.point = np.clip(self.point + 0.1 * np.asarray(action, np.float32), -1.0, 1.0)
        return self.point.copy(), -float(np.linalg.norm(self.point - 0.5)), False, False, {}


def register() -> None:
    """Add the envs to Gymnasium's registry (once per process), with short time limits."""
    for env_id, entry_point in ((CORRIDOR, Corridor), (LINE, Line), (REACH, Reach2D)):
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry_point, max_episode_steps=20)
