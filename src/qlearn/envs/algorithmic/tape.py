"""Gym's algorithmic tasks as one functional JAX env: a read head over an input tape (or grid),
a write head over a target, and a curriculum that lengthens the input, all in the env state.

The dynamics are gym 0.19's `gym/envs/algorithmic/algorithmic_env.py` (removed from gym in 0.20):

- the observation is the input symbol under the read head, or `base` (a blank) off the input;
- an action is `(move, write, symbol)`, given here as one flat index
  `np.ravel_multi_index((move, write, symbol), (n_moves, 2, base))` (`flat_action`);
- one step: if it writes, +1.0 for the next target symbol (the write head advances; the episode
  ends when every target symbol is written), else -0.5 and the episode ends; then the read head
  moves; then, past the time limit, the reward becomes -1.0 and the episode ends;
- at every reset the finished episode's shortfall (its return minus the target length) joins the
  last `window` shortfalls; a full window whose minimum is at least `promotion_shortfall` (and
  `min_length < 30`) lengthens the input by one and empties the window. The window lives in each
  lane's state, as in gym >= 0.17.3 where it belongs to the env instance.

Gym's own end of an episode (a wrong symbol, the whole target written, the task's time limit) is
`terminated`; `truncated` is the registered 200-step limit, which no episode reaches. The six tasks
differ only in their `Task` (base, moves, rows, target rule, curriculum numbers; see `tasks.py`).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.envs.core import EnvSpec, NativeEnv, time_limit

# Gym grows the input while min_length < 30; an input is min_length + {0, 1, 2} symbols long.
MAX_MIN_LENGTH = 30
MAX_WIDTH = MAX_MIN_LENGTH + 2
TAPE_MOVES = ("left", "right")
GRID_MOVES = ("left", "right", "up", "down")
# (dx, dy) of each move: x along the input, y down the rows of a grid.
MOVE_DELTAS = {"left": (-1, 0), "right": (1, 0), "up": (0, -1), "down": (0, 1)}


@dataclasses.dataclass(frozen=True)
class Task:
    """What one algorithmic task is: its alphabet, head moves, targets and curriculum.

    Attributes:
        id: the gym id (`Copy-v0`).
        base: symbols are 0 .. base-1; the observation `base` is a blank.
        moves: the read head's moves, in gym's order (`TAPE_MOVES` or `GRID_MOVES`).
        rows: input rows (1 for a tape).
        max_target: the longest target any input of up to `MAX_WIDTH` columns gives.
        target: `(input [MAX_WIDTH, rows], width) -> (target [max_target], target_length)`, jnp.
        input_from_draw: `(symbols [MAX_WIDTH, rows], size) -> (input, width)`: the input of a
            requested size from uniformly drawn symbols (DuplicatedInput repeats each symbol).
        time_limit: `(width, target_length) -> steps` after which a step earns -1 and ends.
        window, promotion_shortfall, starting_min_length: the curriculum's numbers.
        reward_threshold: gym's "solved" mean return over 100 episodes.
        symbols: the letters the render draws each symbol with (gym's charmap).
    """

    id: str
    base: int
    moves: tuple[str, ...]
    rows: int
    max_target: int
    target: Callable
    input_from_draw: Callable
    time_limit: Callable
    window: int
    promotion_shortfall: float
    starting_min_length: int
    reward_threshold: float
    symbols: str

    @property
    def n_actions(self) -> int:
        return len(self.moves) * 2 * self.base


def flat_action(task: Task, move, write, symbol):
    """The flat action index of `(move, write, symbol)`: `np.ravel_multi_index` in that order."""
    return (move * 2 + write) * task.base + symbol


def tuple_action(task: Task, action) -> tuple[int, int, int]:
    """`(move, write, symbol)` of a flat action index (`np.unravel_index` in that order)."""
    move, write, symbol = np.unravel_index(int(action), (len(task.moves), 2, task.base))
    return int(move), int(write), int(symbol)


@struct.dataclass
class TapeParams:
    """Params of an algorithmic env. Attributes: max_steps: int32 scalar, gym's registered limit."""

    max_steps: jax.Array


@struct.dataclass
class TapeState:
    """One lane's episode and curriculum.

    Attributes:
        draw: [MAX_WIDTH, rows] int32, the symbols drawn at reset (the next episode's input is
            built from them once the curriculum has decided its size).
        size_offset: int32, the drawn 0, 1 or 2 added to `min_length`.
        input: [MAX_WIDTH, rows] int32, the input; columns from `width` on are off the input.
        width: int32, the input's length (gym's `input_width`).
        target: [max_target] int32; target_length: int32.
        head: [2] int32, the read head (x along the input, y down the rows).
        write_head: int32, how many target symbols are written.
        time: int32, steps taken in this episode.
        episode_return: float32, the rewards of this episode so far.
        min_length: int32, the curriculum's shortest input.
        shortfalls: [window] float32, the last shortfalls, the oldest first; count: int32, how many
            of them are filled (the newest `count` entries, at the end).
    """

    draw: jax.Array
    size_offset: jax.Array
    input: jax.Array
    width: jax.Array
    target: jax.Array
    target_length: jax.Array
    head: jax.Array
    write_head: jax.Array
    time: jax.Array
    episode_return: jax.Array
    min_length: jax.Array
    shortfalls: jax.Array
    count: jax.Array


class AlgorithmicEnv(NativeEnv):
    """One of gym's algorithmic tasks (`Task`), native: vmapped lanes, each with its curriculum.

    Observations are `Discrete(base + 1)` (`spec.n_states`); actions are the flat indices of
    `flat_action` (`spec.n_actions`: Copy 20, Reverse 8, ReversedAddition 24).
    `qlearn.to_gymnasium(env)` gives gym's `Tuple(Discrete(moves), Discrete(2), Discrete(base))`
    face with the ansi render (`gymnasium_face.py`).

    Args:
        task: the task (`qlearn.envs.algorithmic.TASKS[id]`).
        max_episode_steps: the registered time limit (200), None for none.
    """

    penalty_rewards = (-0.5, -1.0)

    def __init__(self, task: Task, max_episode_steps: int | None = 200):
        self.task = task
        # uniforms per reset: [0] the size offset, then one per input cell, column-major.
        self.noise_size = 1 + MAX_WIDTH * task.rows
        self.max_episode_steps = max_episode_steps
        self.spec = EnvSpec(task.id, task.n_actions, task.base + 1, max_steps=max_episode_steps,
                            reward_threshold=task.reward_threshold)

    @property
    def default_params(self) -> TapeParams:
        return TapeParams(max_steps=time_limit(self.max_episode_steps))

    # -- reset and curriculum ------------------------------------------------------------------
    def reset_env(self, noise: jax.Array, params) -> TapeState:
        """A first episode (the curriculum at its start) from the uniforms `noise` [noise_size]."""
        task = self.task
        draw = jnp.minimum(jnp.floor(noise[1:] * task.base), task.base - 1).astype(jnp.int32)
        offset = jnp.minimum(jnp.floor(noise[0] * 3), 2).astype(jnp.int32)
        return self.start_episode(draw.reshape(MAX_WIDTH, task.rows), offset, jnp.int32(task.starting_min_length),
                                  jnp.zeros(task.window, jnp.float32), jnp.int32(0))

    def start_episode(self, draw, size_offset, min_length, shortfalls, count) -> TapeState:
        """The episode of size `min_length + size_offset` on the drawn symbols, with this curriculum."""
        task = self.task
        inputs, width = task.input_from_draw(draw, min_length + size_offset)
        target, target_length = task.target(inputs, width)
        return TapeState(draw=draw, size_offset=size_offset, input=inputs, width=width, target=target,
                         target_length=target_length, head=jnp.zeros(2, jnp.int32), write_head=jnp.int32(0),
                         time=jnp.int32(0), episode_return=jnp.float32(0.0), min_length=min_length,
                         shortfalls=shortfalls, count=count)

    def level_up(self, state: TapeState):
        """The curriculum after `state`'s episode: `(min_length, shortfalls, count)` (gym's
        `_check_levelup`, run at the reset that follows)."""
        task = self.task
        shortfalls = jnp.roll(state.shortfalls, -1).at[-1].set(state.episode_return - state.target_length)
        count = jnp.minimum(state.count + 1, task.window)
        promote = ((count == task.window) & (shortfalls.min() >= task.promotion_shortfall)
                   & (state.min_length < MAX_MIN_LENGTH))
        return (state.min_length + promote.astype(jnp.int32), shortfalls, jnp.where(promote, 0, count))

    def next_episode(self, state: TapeState, drawn: TapeState) -> TapeState:
        """The episode after `state`'s: `drawn`'s symbols, the curriculum updated by `state`."""
        return self.start_episode(drawn.draw, drawn.size_offset, *self.level_up(state))

    # -- dynamics ------------------------------------------------------------------------------
    def observe(self, state: TapeState) -> jax.Array:
        """int32: the symbol under the read head, or `base` off the input."""
        x, y = state.head[0], state.head[1]
        inside = (x >= 0) & (x < state.width) & (y >= 0) & (y < self.task.rows)
        symbol = state.input[jnp.clip(x, 0, MAX_WIDTH - 1), jnp.clip(y, 0, self.task.rows - 1)]
        return jnp.where(inside, symbol, self.task.base).astype(jnp.int32)

    def step_env(self, noise: jax.Array, state: TapeState, action, params):
        """Write, then move, then the time limit: `(state, reward, terminated, success)`; `state`
        has `time` advanced (gym counts it inside the env)."""
        del noise, params
        task = self.task
        move, write, symbol = jnp.unravel_index(action, (len(task.moves), 2, task.base))
        writes = write == 1
        time = state.time + 1
        expected = state.target[jnp.clip(state.write_head, 0, task.max_target - 1)]
        correct = writes & (state.write_head < state.target_length) & (symbol == expected)
        write_head = state.write_head + writes.astype(jnp.int32)
        all_written = write_head >= state.target_length
        reward = jnp.where(writes, jnp.where(correct, 1.0, -0.5), 0.0)
        terminated = writes & (~correct | all_written)
        deltas = jnp.asarray([MOVE_DELTAS[name] for name in task.moves], jnp.int32)
        head = state.head + deltas[move]
        late = time > task.time_limit(state.width, state.target_length)
        reward = jnp.where(late, -1.0, reward).astype(jnp.float32)
        success = terminated & correct & all_written & ~late
        new_state = state.replace(head=head, write_head=write_head, time=time,
                                  episode_return=state.episode_return + reward)
        return new_state, reward, terminated | late, success

    def step_with_reset(self, noise: jax.Array, state: TapeState, action, params, reset_state: TapeState):
        """One step; at an episode's end the next one starts on `reset_state`'s drawn symbols with
        this lane's curriculum updated by the finished episode."""
        next_state, reward, terminated, success = self.step_env(noise, state, action, params)
        truncated = next_state.time >= params.max_steps
        done = terminated | truncated
        following = self.next_episode(next_state, reset_state)
        new_state = jax.tree.map(lambda r, n: jnp.where(done, r, n), following, next_state)
        info = {"final_observation": self.observe(next_state), "penalty": self.is_penalty(reward), "success": success}
        return self.observe(new_state), new_state, reward, terminated, truncated, info
