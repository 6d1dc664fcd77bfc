"""Toy-text envs of a user's own, for the P-table and `module:Id` tests: importing this module
registers them with Gymnasium (as a user's package would).

- `WindyGridworld-v0`: Sutton and Barto's windy gridworld (Example 6.5): 7 x 10, the wind pushes
  up by 0, 0, 0, 1, 1, 1, 2, 2, 1, 0 cells per column, -1 a step until the goal. The shortest
  path takes 15 steps.
- `LyingGridworld-v0`: the same env, whose `P` forgets the wind in column 6.
- `TwoChoices-v0`: a hand-solved MDP (see `TwoChoices`).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

ROWS, COLS = 7, 10
WIND = (0, 0, 0, 1, 1, 1, 2, 2, 1, 0)
START, GOAL = (3, 0), (3, 7)
MOVES = ((-1, 0), (0, 1), (1, 0), (0, -1))  # up, right, down, left


def windy_move(state: int, action: int, wind=WIND) -> int:
    row, col = divmod(state, COLS)
    d_row, d_col = MOVES[action]
    row = min(max(row + d_row - wind[col], 0), ROWS - 1)
    col = min(max(col + d_col, 0), COLS - 1)
    return row * COLS + col


class WindyGridworld(gymnasium.Env):
    """Toy-text style: `self.s`, a `P` table, `initial_state_distrib`; `step` follows its own rule."""

    metadata = {"render_modes": []}
    table_wind = WIND

    def __init__(self):
        self.observation_space, self.action_space = spaces.Discrete(ROWS * COLS), spaces.Discrete(4)
        goal = GOAL[0] * COLS + GOAL[1]
        self.P = {s: {a: [(1.0, windy_move(s, a, self.table_wind), -1.0, windy_move(s, a, self.table_wind) == goal)]
                      for a in range(4)} for s in range(ROWS * COLS)}
        self.P[goal] = {a: [(1.0, goal, 0.0, True)] for a in range(4)}
        self.initial_state_distrib = np.eye(ROWS * COLS)[START[0] * COLS + START[1]]
        self.s = START[0] * COLS + START[1]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = START[0] * COLS + START[1]
        return self.s, {}

    def step(self, action):
        goal = GOAL[0] * COLS + GOAL[1]
        if self.s == goal:
            return self.s, 0.0, True, False, {}
        self.s = windy_move(self.s, int(action))
        return self.s, -1.0, self.s == goal, False, {}


class LyingGridworld(WindyGridworld):
    """Its table says column 6 has no wind; its step still blows there."""

    table_wind = WIND[:6] + (0,) + WIND[7:]


class TwoChoices(gymnasium.Env):
    """From state 0: action 0 ends at once with reward 1; action 1 goes to state 1 (reward 0), where
    either action ends with reward 10 with probability 0.5, else 0. With gamma 0.9 the optimum is
    V(1) = 5, V(0) = max(1, 0.9 * 5) = 4.5, by hand."""

    metadata = {"render_modes": []}

    def __init__(self):
        self.observation_space, self.action_space = spaces.Discrete(3), spaces.Discrete(2)
        self.P = {0: {0: [(1.0, 2, 1.0, True)], 1: [(1.0, 1, 0.0, False)]},
                  1: {a: [(0.5, 2, 10.0, True), (0.5, 2, 0.0, True)] for a in range(2)},
                  2: {a: [(1.0, 2, 0.0, True)] for a in range(2)}}
        self.s = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = 0
        return 0, {}

    def step(self, action):
        outcomes = self.P[self.s][int(action)]
        k = self.np_random.choice(len(outcomes), p=[p for p, *_ in outcomes])
        _, self.s, reward, terminated = outcomes[k]
        return self.s, reward, terminated, False, {}


for _id, _cls, _steps in (("WindyGridworld-v0", WindyGridworld, 200), ("LyingGridworld-v0", LyingGridworld, 200),
                          ("TwoChoices-v0", TwoChoices, None)):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_cls, max_episode_steps=_steps)
