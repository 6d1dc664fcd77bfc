"""FrozenLake: Gymnasium's FrozenLake-v1 (any map, slippery or not) as a table-driven JAX env.

States are `row * ncol + col`; actions 0 left, 1 down, 2 right, 3 up. On slippery ice the agent
moves as intended with `success_rate` and to either perpendicular side with the rest, split evenly.
Holes and the goal end the episode; `reward_schedule` is (goal, hole, frozen) rewards.
"""

from __future__ import annotations

import numbers

import jax.numpy as jnp
import numpy as np

from qlearn.envs._checks import check_flag, check_max_steps, check_probability
from qlearn.envs.core import EnvSpec, TabularEnv, TransitionTable
from qlearn.errors import QlearnError

MAPS = {
    "4x4": ("SFFF", "FHFH", "FFFH", "HFFG"),
    "8x8": (
        "SFFFFFFF",
        "FFFFFFFF",
        "FFFHFFFF",
        "FFFFFHFF",
        "FFFHFFFF",
        "FHHFFFHF",
        "FHFFHFHF",
        "FFFHFFFG",
    ),
}
LEFT, DOWN, RIGHT, UP = range(4)
TILES = "SFHG"
# Gymnasium's registered time limits, by id.
REGISTERED = "registered"  # max_episode_steps: Gymnasium's registered limit for the map's size
REGISTERED_LIMITS = {"FrozenLake-v1": 100, "FrozenLake8x8-v1": 200}
REWARD_THRESHOLDS = {"FrozenLake-v1": 0.70, "FrozenLake8x8-v1": 0.85}


def _goal_reachable(board: np.ndarray) -> bool:
    """Whether a 'G' can be reached from the top-left corner without crossing an 'H'."""
    walkable = board != "H"
    reached = np.zeros(board.shape, bool)
    reached[0, 0] = True
    while True:
        grown = reached.copy()
        grown[1:] |= reached[:-1]
        grown[:-1] |= reached[1:]
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown &= walkable
        grown[0, 0] = True
        if (grown == reached).all():
            return bool((grown & (board == "G")).any())
        reached = grown


def generate_random_map(size: int = 8, p: float = 0.8, seed: int | None = None) -> list[str]:
    """A random `size` x `size` map with a path from S (top left) to G (bottom right).

    Each tile is frozen with probability `p`, else a hole; boards are redrawn until one is
    solvable. For the same `seed` this returns the same map as Gymnasium's `generate_random_map`
    (it draws from the same numpy Generator in the same order).
    """
    if isinstance(size, bool) or not isinstance(size, numbers.Integral) or size < 2:
        raise QlearnError(f"size={size!r} is not allowed; give an int of at least 2, such as 8.")
    p = check_probability("p", p, open_low=True)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0):
        raise QlearnError(f"seed={seed!r} is not allowed; give a non-negative int or None.")
    rng = np.random.default_rng(seed)  # what gymnasium.utils.seeding.np_random(seed) builds
    while True:
        board = rng.choice(["F", "H"], (size, size), p=[p, 1 - p])
        board[0, 0], board[-1, -1] = "S", "G"
        if _goal_reachable(board):
            return ["".join(row) for row in board]


def _as_rows(desc) -> list[str]:
    """`desc` (strings, bytes, lists of letters or a char array) as a list of row strings."""
    rows = []
    for row in np.asarray(desc, dtype=object) if isinstance(desc, np.ndarray) else desc:
        if isinstance(row, (bytes, np.bytes_)):
            row = row.decode()
        elif not isinstance(row, str):
            row = "".join(c.decode() if isinstance(c, (bytes, np.bytes_)) else str(c) for c in row)
        rows.append(row)
    return rows


def check_desc(desc) -> np.ndarray:
    """The map as a [rows, cols] array of letters, or a QlearnError explaining what is wrong."""
    try:
        rows = _as_rows(desc)
    except TypeError:
        raise QlearnError(f"desc={desc!r} is not a map; give a list of equal-length strings such as {list(MAPS['4x4'])}.") from None
    if not rows or not rows[0]:
        raise QlearnError(f"desc={desc!r} is empty; give a list of equal-length strings such as {list(MAPS['4x4'])}.")
    if len({len(row) for row in rows}) != 1:
        raise QlearnError(f"desc has rows of lengths {[len(r) for r in rows]}; every row must be as long as the first.")
    letters = set("".join(rows))
    if not letters <= set(TILES):
        raise QlearnError(f"desc uses the letters {sorted(letters - set(TILES))}; only S, F, H and G are allowed.")
    if "S" not in letters:
        raise QlearnError("desc has no start tile 'S'; put at least one S (several are drawn uniformly).")
    return np.array([list(row) for row in rows])


def _move(rows: np.ndarray, cols: np.ndarray, direction: int, shape) -> tuple[np.ndarray, np.ndarray]:
    """Position after one move in `direction`, clamped to the grid."""
    n_rows, n_cols = shape
    if direction == LEFT:
        return rows, np.maximum(cols - 1, 0)
    if direction == DOWN:
        return np.minimum(rows + 1, n_rows - 1), cols
    if direction == RIGHT:
        return rows, np.minimum(cols + 1, n_cols - 1)
    return np.maximum(rows - 1, 0), cols


def build_table(board: np.ndarray, is_slippery=True, success_rate=1 / 3, reward_schedule=(1, 0, 0)) -> TransitionTable:
    """Gymnasium's FrozenLake `P` and `initial_state_distrib` for `board` ([S, 4, K] arrays)."""
    n_states = board.size
    rows, cols = np.divmod(np.arange(n_states), board.shape[1])
    tiles = board.ravel()
    goal_reward, hole_reward, frozen_reward = reward_schedule
    fail_rate = (1.0 - success_rate) / 2.0
    width = 3 if is_slippery else 1
    shape = (n_states, 4, width)
    probs = np.zeros(shape, np.float32)
    next_state = np.zeros(shape, np.int32)
    for action in range(4):
        directions = [(action - 1) % 4, action, (action + 1) % 4] if is_slippery else [action]
        chances = [fail_rate, success_rate, fail_rate] if is_slippery else [1.0]
        for k, (direction, chance) in enumerate(zip(directions, chances)):
            new_rows, new_cols = _move(rows, cols, direction, board.shape)
            next_state[:, action, k] = new_rows * board.shape[1] + new_cols
            probs[:, action, k] = chance
    landed = tiles[next_state]
    reward = np.select([landed == "G", landed == "H"], [goal_reward, hole_reward], frozen_reward).astype(np.float32)
    terminated = (landed == "G") | (landed == "H")
    # Holes and the goal are absorbing: one certain self-loop, reward 0 (padding copies it).
    ended = ((tiles == "G") | (tiles == "H"))[:, None, None]
    next_state = np.where(ended, np.arange(n_states)[:, None, None], next_state)
    probs = np.where(ended, np.eye(width, dtype=np.float32)[0], probs)
    reward = np.where(ended, 0.0, reward).astype(np.float32)
    terminated = np.where(ended, True, terminated)
    success = terminated & (tiles[next_state] == "G")
    initial = (tiles == "S").astype(np.float32)
    return TransitionTable(
        probs=jnp.asarray(probs),
        next_state=jnp.asarray(next_state),
        reward=jnp.asarray(reward),
        terminated=jnp.asarray(terminated),
        success=jnp.asarray(success),
        initial=jnp.asarray(initial / initial.sum()),
    )


def _check_schedule(reward_schedule) -> tuple[float, float, float]:
    """(goal, hole, frozen) rewards as floats, else a QlearnError."""
    try:
        values = tuple(reward_schedule)
        ok = len(values) == 3 and all(isinstance(v, numbers.Real) for v in values)
    except TypeError:
        ok = False
    if not ok:
        raise QlearnError(f"reward_schedule={reward_schedule!r} is not allowed; give three numbers (goal, hole, frozen) such as (1, 0, 0).")
    return values


class FrozenLake(TabularEnv):
    """Gymnasium's FrozenLake-v1 / FrozenLake8x8-v1, with any map.

    Args:
        desc: the map as rows of S/F/H/G; None takes `map_name` (None there too: a random 8x8 map,
            drawn unseeded as Gymnasium does; use `generate_random_map(seed=...)` to reproduce one).
        map_name: "4x4" or "8x8".
        is_slippery, success_rate, reward_schedule: as in Gymnasium.
        max_episode_steps: the time limit; None lifts it (as for Taxi); by default ("registered")
            Gymnasium's registered limit for the map's size: 100 for a 4x4 map (FrozenLake-v1),
            200 for any other size (FrozenLake8x8-v1). (`qlearn.envs.make(id, ...)` uses the
            limit registered for `id`, as gymnasium.make does.)
    """

    def __init__(
        self,
        desc=None,
        map_name: str | None = "4x4",
        is_slippery: bool = True,
        success_rate: float = 1.0 / 3.0,
        reward_schedule=(1, 0, 0),
        max_episode_steps: int | None | str = REGISTERED,
    ):
        if desc is None and map_name is None:
            desc = generate_random_map()
        elif desc is None:
            if map_name not in MAPS:
                raise QlearnError(f"map_name={map_name!r} is not a map; use '4x4', '8x8', or None for a random 8x8 map.")
            board = check_desc(MAPS[map_name])
        if desc is not None:
            board = check_desc(desc)
        self.desc = ["".join(row) for row in board]
        self.is_slippery = check_flag("is_slippery", is_slippery)
        self.success_rate = check_probability("success_rate", success_rate)
        self.reward_schedule = _check_schedule(reward_schedule)
        env_id = "FrozenLake8x8-v1" if desc is None and map_name == "8x8" else "FrozenLake-v1"
        if isinstance(max_episode_steps, str) and max_episode_steps == REGISTERED:
            max_steps = 100 if board.shape == (4, 4) else 200
        else:
            max_steps = check_max_steps(max_episode_steps)
        kwargs = {} if desc is None else {"desc": list(self.desc)}
        if not self.is_slippery:
            kwargs["is_slippery"] = False
        if self.success_rate != 1.0 / 3.0:
            kwargs["success_rate"] = self.success_rate
        if self.reward_schedule != (1, 0, 0):
            kwargs["reward_schedule"] = self.reward_schedule
        if max_steps != REGISTERED_LIMITS[env_id]:
            kwargs["max_episode_steps"] = max_steps
        spec = EnvSpec(env_id, 4, board.size, max_steps=max_steps, reward_threshold=REWARD_THRESHOLDS[env_id], kwargs=kwargs)
        table = build_table(board, self.is_slippery, self.success_rate, self.reward_schedule)
        super().__init__(spec, table)
