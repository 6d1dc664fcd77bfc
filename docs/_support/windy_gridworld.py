"""Sutton and Barto's windy gridworld (Example 6.5), written the way Gymnasium's toy-text envs are.

A 7 x 10 grid; the agent starts at row 3, column 0 and must reach row 3, column 7. A crosswind
blows up through the middle columns (0, 0, 0, 1, 1, 1, 2, 2, 1, 0 cells a step); every step costs
-1. The env keeps its state in `self.s` and its dynamics in a table `P`, with the start in
`initial_state_distrib`: that is all qlearn needs to compile it. Importing this module registers it.
"""

import gymnasium
import numpy as np
from gymnasium import spaces

ROWS, COLS = 7, 10
WIND = [0, 0, 0, 1, 1, 1, 2, 2, 1, 0]
START, GOAL = 3 * COLS + 0, 3 * COLS + 7
MOVES = {0: (-1, 0), 1: (0, 1), 2: (1, 0), 3: (0, -1)}  # up, right, down, left


def next_state(s: int, action: int) -> int:
    """Move, then get blown up by the wind of the column you left, staying on the grid."""
    row, col = divmod(s, COLS)
    d_row, d_col = MOVES[action]
    row = min(max(row + d_row - WIND[col], 0), ROWS - 1)
    col = min(max(col + d_col, 0), COLS - 1)
    return row * COLS + col


class WindyGridworld(gymnasium.Env):
    metadata = {"render_modes": []}

    def __init__(self):
        self.observation_space = spaces.Discrete(ROWS * COLS)
        self.action_space = spaces.Discrete(4)
        # P[s][a] = [(probability, next state, reward, terminated)], as in Gymnasium's toy text.
        self.P = {s: {a: [(1.0, next_state(s, a), -1.0, next_state(s, a) == GOAL)] for a in range(4)}
                  for s in range(ROWS * COLS)}
        self.P[GOAL] = {a: [(1.0, GOAL, 0.0, True)] for a in range(4)}
        self.initial_state_distrib = np.eye(ROWS * COLS)[START]
        self.s = START

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = START
        return self.s, {}

    def step(self, action):
        self.s = next_state(self.s, int(action))
        return self.s, -1.0, self.s == GOAL, False, {}


if "WindyGridworld-v0" not in gymnasium.registry:  # importing twice registers once
    gymnasium.register(id="WindyGridworld-v0", entry_point=WindyGridworld, max_episode_steps=200)
