"""An algorithmic task as a `gymnasium.Env` with gym's spaces and render (`to_gymnasium(env)`).

Actions are gym's `Tuple(Discrete(moves), Discrete(2), Discrete(base))`; a flat index (what a
Q-table's greedy action is, `np.ravel_multi_index((move, write, symbol), ...)`) is taken too.
The compiled native step runs on the host; `reset` runs the curriculum on the episode before it,
finished or not, as gym's `reset` did.
"""

from __future__ import annotations

import gymnasium
import jax
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from qlearn.envs.algorithmic.render import Frame, render_text
from qlearn.envs.algorithmic.tape import AlgorithmicEnv, flat_action
from qlearn.errors import QlearnError


def _functions(env: AlgorithmicEnv) -> dict:
    """The env's jitted pieces, compiled once per env object."""
    fns = env.__dict__.get("_face_functions")
    if fns is None:
        def first(noise, params):
            return env.reset_env(noise, params)

        def following(noise, state, params):
            return env.next_episode(state, env.reset_env(noise, params))

        def step(state, action, params):
            next_state, reward, terminated, success = env.step_env(None, state, action, params)
            return next_state, reward, terminated, next_state.time >= params.max_steps, success, env.observe(next_state)

        fns = {"first": jax.jit(first), "following": jax.jit(following), "step": jax.jit(step),
               "observe": jax.jit(env.observe)}
        env.__dict__["_face_functions"] = fns
    return fns


def frame_of(state, last_action: tuple[int, int, int] | None, last_reward: float) -> Frame:
    """What the render shows of the native `state` (one lane's `TapeState`), as host values."""
    state = jax.device_get(state)
    width, length = int(state.width), int(state.target_length)
    return Frame(inputs=np.asarray(state.input)[:width], head=(int(state.head[0]), int(state.head[1])),
                 target=[int(v) for v in state.target[:length]], write_head=int(state.write_head),
                 time=int(state.time), last_action=last_action, last_reward=last_reward,
                 episode_return=float(state.episode_return))


class AlgorithmicGymnasiumEnv(gymnasium.Env):
    """Gym's algorithmic task `env.task` as a Gymnasium env (see the module docstring)."""

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, env: AlgorithmicEnv, params=None, render_mode: str | None = None, seed: int | None = None):
        if render_mode not in (None, "ansi"):
            raise QlearnError(f"render_mode={render_mode!r} is not supported by {env.spec.id}; use None or 'ansi' "
                              "(gym drew these tasks as text).")
        self.native = env
        self.task = env.task
        self.params = env.default_params if params is None else params
        self.observation_space = spaces.Discrete(self.task.base + 1)
        self.action_space = spaces.Tuple((spaces.Discrete(len(self.task.moves)), spaces.Discrete(2),
                                          spaces.Discrete(self.task.base)))
        self.render_mode = render_mode
        self._fns = _functions(env)
        self._state = None
        self._episode_over = False
        self._last_action: tuple[int, int, int] | None = None
        self._last_reward = 0.0
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self.spec = gymnasium.envs.registration.EnvSpec(
            id=env.spec.id, entry_point=lambda render_mode=None: AlgorithmicGymnasiumEnv(env, self.params, render_mode),
            reward_threshold=env.spec.reward_threshold, max_episode_steps=None)

    @property
    def min_length(self) -> int:
        """The curriculum's current shortest input."""
        return int(self._state.min_length)

    @property
    def state(self):
        """The native `TapeState` of the current episode."""
        return self._state

    def _noise(self) -> np.ndarray:
        return self.np_random.random(self.native.noise_size).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode; the one before it (if any) counts for the curriculum, as in gym."""
        super().reset(seed=seed)
        if self._state is None:
            self._state = self._fns["first"](self._noise(), self.params)
        else:
            self._state = self._fns["following"](self._noise(), self._state, self.params)
        self._episode_over, self._last_action, self._last_reward = False, None, 0.0
        return int(self._fns["observe"](self._state)), {}

    def _as_tuple(self, action) -> tuple[int, int, int]:
        if isinstance(action, (int, np.integer)) and 0 <= int(action) < self.native.spec.n_actions:
            return tuple(int(v) for v in np.unravel_index(int(action), (len(self.task.moves), 2, self.task.base)))
        try:
            if self.action_space.contains(tuple(int(v) for v in action)):
                return tuple(int(v) for v in action)
        except (TypeError, ValueError):
            pass
        raise QlearnError(f"action={action!r} is not in {self.action_space}; give (move, write, symbol) or a flat "
                          f"index in [0, {self.native.spec.n_actions}).")

    def step(self, action):
        """`(obs, reward, terminated, truncated, info)`; info has `penalty` and `success`."""
        if self._state is None or self._episode_over:
            raise gymnasium.error.ResetNeeded("Call reset() before step() (at the start and after an episode ends).")
        move_write_symbol = self._as_tuple(action)
        flat = flat_action(self.task, *move_write_symbol)
        state, reward, terminated, truncated, success, obs = self._fns["step"](self._state, flat, self.params)
        self._state, self._last_action, self._last_reward = state, move_write_symbol, float(reward)
        terminated, truncated = bool(terminated), bool(truncated)
        self._episode_over = terminated or truncated
        info = {"penalty": bool(self.native.is_penalty(reward)), "success": bool(success)}
        return int(obs), float(reward), terminated, truncated, info

    def render(self):
        """The tape as gym's ansi render drew it (a str)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() was called without a render_mode; pass render_mode='ansi' to to_gymnasium.")
            return None
        if self._state is None:
            raise gymnasium.error.ResetNeeded("Call reset() before render().")
        return render_text(self.task, frame_of(self._state, self._last_action, self._last_reward))
