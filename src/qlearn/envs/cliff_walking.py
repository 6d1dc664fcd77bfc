"""CliffWalking: Gymnasium's CliffWalking-v1 (and its slippery variant) as a table-driven JAX env.

A 4 x 12 grid, states `row * 12 + col`, actions 0 up, 1 right, 2 down, 3 left. Every step costs
-1; stepping onto the cliff (row 3, columns 1-10) costs -100 and sends the agent back to the start
(3, 0) without ending the episode; reaching the goal (3, 11) ends it. Slippery: the intended move
and both perpendicular ones with probability 1/3 each. No time limit unless one is given.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from qlearn.envs._checks import check_flag, check_max_steps
from qlearn.envs.core import EnvSpec, TabularEnv, TransitionTable

SHAPE = (4, 12)
START = 3 * 12 + 0
GOAL = 3 * 12 + 11
UP, RIGHT, DOWN, LEFT = range(4)
STEP_DELTAS = {UP: (-1, 0), RIGHT: (0, 1), DOWN: (1, 0), LEFT: (0, -1)}
CLIFF_REWARD = -100.0


def build_table(is_slippery: bool = False) -> TransitionTable:
    """Gymnasium's CliffWalking `P` and `initial_state_distrib` ([48, 4, K] arrays)."""
    n_rows, n_cols = SHAPE
    n_states = n_rows * n_cols
    rows, cols = np.divmod(np.arange(n_states), n_cols)
    width = 3 if is_slippery else 1
    shape = (n_states, 4, width)
    next_state = np.zeros(shape, np.int32)
    for action in range(4):
        directions = [(action - 1) % 4, action, (action + 1) % 4] if is_slippery else [action]
        for k, direction in enumerate(directions):
            d_row, d_col = STEP_DELTAS[direction]
            new_rows = np.clip(rows + d_row, 0, n_rows - 1)
            new_cols = np.clip(cols + d_col, 0, n_cols - 1)
            next_state[:, action, k] = new_rows * n_cols + new_cols
    landed_row, landed_col = np.divmod(next_state, n_cols)
    on_cliff = (landed_row == n_rows - 1) & (landed_col >= 1) & (landed_col <= n_cols - 2)
    reward = np.where(on_cliff, CLIFF_REWARD, -1.0).astype(np.float32)
    next_state = np.where(on_cliff, START, next_state)
    terminated = next_state == GOAL
    initial = np.zeros(n_states, np.float32)
    initial[START] = 1.0
    return TransitionTable(
        probs=jnp.full(shape, 1.0 / width, jnp.float32),
        next_state=jnp.asarray(next_state, jnp.int32),
        reward=jnp.asarray(reward),
        terminated=jnp.asarray(terminated),
        success=jnp.asarray(terminated),
        initial=jnp.asarray(initial),
    )


class CliffWalking(TabularEnv):
    """Gymnasium's CliffWalking-v1 (`is_slippery=True`: CliffWalkingSlippery-v1)."""

    penalty_rewards = (CLIFF_REWARD,)

    def __init__(self, is_slippery: bool = False, max_episode_steps: int | None = None):
        self.is_slippery = check_flag("is_slippery", is_slippery)
        max_steps = check_max_steps(max_episode_steps)
        env_id = "CliffWalkingSlippery-v1" if self.is_slippery else "CliffWalking-v1"
        kwargs = {} if max_steps is None else {"max_episode_steps": max_steps}
        spec = EnvSpec(env_id, 4, SHAPE[0] * SHAPE[1], max_steps=max_steps, kwargs=kwargs)
        super().__init__(spec, build_table(self.is_slippery))

    def grid_layout(self) -> dict:
        """How the states lie on the 4 x 12 grid, for plots (see `FrozenLake.grid_layout`)."""
        tiles = np.full(SHAPE, " ")
        tiles[3, 1:11], tiles[3, 0], tiles[3, 11] = "C", "S", "G"
        return {"shape": SHAPE, "moves": ("up", "right", "down", "left"), "tiles": tiles,
                "blocked": set("CG"), "start": 36}
