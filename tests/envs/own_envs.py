"""Toy-text envs of a user's own, for the P-table and `module:Id` tests: importing this module
registers them with Gymnasium (as a user's package would).

- `WindyGridworld-v0`: the tutorial's Sutton and Barto windy gridworld (Example 6.5): 7 x 10, the
  wind pushes up by 0, 0, 0, 1, 1, 1, 2, 2, 1, 0 cells per column, -1 a step until the goal. The
  shortest path takes 15 steps.
- `LyingGridworld-v0`: the same env, whose `P` forgets the wind in column 6.
- `TwoChoices-v0`: a hand-solved MDP (see `TwoChoices`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium
from gymnasium import spaces

# The tutorial's windy gridworld (docs/_support/windy_gridworld.py) is the one tested; importing it
# registers WindyGridworld-v0.
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "docs" / "_support"))
from windy_gridworld import COLS, GOAL, MOVES, ROWS, WIND, WindyGridworld  # noqa: E402

class LyingGridworld(WindyGridworld):
    """Its table says column 6 has no wind; its step still blows there."""

    def __init__(self):
        super().__init__()
        still_air = WIND[:6] + [0] + WIND[7:]
        for s in range(ROWS * COLS):
            if s % COLS == 6:
                self.P[s] = {a: [(1.0, windy_move(s, a, still_air), -1.0, windy_move(s, a, still_air) == GOAL)]
                             for a in range(4)}


def windy_move(s: int, action: int, wind=WIND) -> int:
    """The windy gridworld's move under `wind` (the tutorial's `next_state` for its own wind)."""
    row, col = divmod(s, COLS)
    d_row, d_col = MOVES[action]
    return min(max(row + d_row - wind[col], 0), ROWS - 1) * COLS + min(max(col + d_col, 0), COLS - 1)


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


for _id, _cls, _steps in (("LyingGridworld-v0", LyingGridworld, 200), ("TwoChoices-v0", TwoChoices, None)):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_cls, max_episode_steps=_steps)
