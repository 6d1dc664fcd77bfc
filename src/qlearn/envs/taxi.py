"""Taxi: Gymnasium's Taxi-v4 (Dietterich's smartcab) as a table-driven JAX env.

500 states `((taxi_row * 5 + taxi_col) * 5 + pass_loc) * 4 + dest`, 6 actions (south, north, east,
west, pickup, dropoff). The table equals Gymnasium's `TaxiEnv(...).P` for dry and rainy roads;
the fickle passenger (who may change destination on the first move after pickup) lives in
`TaxiState.fickle_pending` and is applied in `step_env`, so it is not part of the table.

Noise layout of one step (`noise_size`): without a fickle passenger `[transition, reset_state]`;
with one `[transition, new_destination, reset_fickle_coin, reset_state]`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.envs._checks import check_flag, check_max_steps, check_probability
from qlearn.envs.core import (
    EnvSpec,
    TabularEnv,
    TabularParams,
    TabularState,
    TransitionTable,
    categorical_sample,
)

MAP = (
    "+---------+",
    "|R: | : :G|",
    "| : | : : |",
    "| : : : : |",
    "| | : | : |",
    "|Y| : |B: |",
    "+---------+",
)
# (row, col) of the Red, Green, Yellow and Blue stands; pass_loc 4 means "in the taxi".
LOCS = ((0, 0), (0, 4), (4, 0), (4, 3))
N_ROWS = N_COLS = 5
N_STATES, N_ACTIONS = 500, 6
SOUTH, NORTH, EAST, WEST, PICKUP, DROPOFF = range(N_ACTIONS)
IN_TAXI = 4
# Rainy drift, per heading: (left, right) in the navigation convention Gymnasium uses.
LATERAL = {SOUTH: (EAST, WEST), NORTH: (WEST, EAST), EAST: (NORTH, SOUTH), WEST: (SOUTH, NORTH)}


def encode(taxi_row, taxi_col, pass_loc, dest):
    """State index of a taxi position, passenger location (0-4) and destination (0-3)."""
    return ((taxi_row * N_COLS + taxi_col) * 5 + pass_loc) * 4 + dest


def decode(state):
    """`(taxi_row, taxi_col, pass_loc, dest)` of a state index (ints or arrays)."""
    return state // 100, (state // 20) % 5, (state // 4) % 5, state % 4


def _open_sides() -> tuple[np.ndarray, np.ndarray]:
    """[5, 5] bool: whether the taxi can move east / west from each cell (no wall, not the edge)."""
    east = np.array([[MAP[1 + r][2 * c + 2] == ":" for c in range(N_COLS)] for r in range(N_ROWS)])
    west = np.array([[MAP[1 + r][2 * c] == ":" for c in range(N_COLS)] for r in range(N_ROWS)])
    return east, west


def _stand_index(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Index of the stand at each (row, col), or -1 off the stands."""
    index = np.full(rows.shape, -1)
    for i, (r, c) in enumerate(LOCS):
        index[(rows == r) & (cols == c)] = i
    return index


def _move(rows: np.ndarray, cols: np.ndarray, action: int) -> tuple[np.ndarray, np.ndarray]:
    """Taxi position after a dry move: blocked by the walls and the grid edge."""
    east, west = _open_sides()
    if action == SOUTH:
        return np.minimum(rows + 1, N_ROWS - 1), cols
    if action == NORTH:
        return np.maximum(rows - 1, 0), cols
    if action == EAST:
        return rows, cols + east[rows, cols]
    return rows, cols - west[rows, cols]


def build_table(is_rainy: bool = False, rainy_probability: float = 0.8) -> TransitionTable:
    """Gymnasium's Taxi-v4 `P` and `initial_state_distrib` as a dense table ([500, 6, K])."""
    states = np.arange(N_STATES)
    rows, cols, pass_loc, dest = decode(states)
    width = 3 if is_rainy else 1
    shape = (N_STATES, N_ACTIONS, width)
    probs = np.zeros(shape, np.float32)
    next_state = np.repeat(states[:, None, None], N_ACTIONS * width, 1).reshape(shape)
    reward = np.full(shape, -1.0, np.float32)
    terminated = np.zeros(shape, bool)

    lateral_probability = (1.0 - rainy_probability) / 2.0
    for action in (SOUTH, NORTH, EAST, WEST):
        ahead = encode(*_move(rows, cols, action), pass_loc, dest)
        if not is_rainy:
            next_state[:, action, 0] = ahead
            probs[:, action, 0] = 1.0
            continue
        # A blocked move stays put with all three probabilities (no drift either).
        moved = ahead != states
        left, right = (encode(*_move(rows, cols, side), pass_loc, dest) for side in LATERAL[action])
        next_state[:, action] = np.where(moved[:, None], np.stack([ahead, left, right], 1), states[:, None])
        probs[:, action] = (rainy_probability, lateral_probability, lateral_probability)

    stand = _stand_index(rows, cols)
    in_taxi = pass_loc == IN_TAXI
    # Pickup: legal only at the passenger's stand.
    picked = (pass_loc < IN_TAXI) & (stand == pass_loc)
    next_state[:, PICKUP, :] = np.where(picked, encode(rows, cols, IN_TAXI, dest), states)[:, None]
    reward[:, PICKUP, :] = np.where(picked, -1.0, -10.0)[:, None]
    # Dropoff: +20 and the end at the destination; at another stand the passenger just gets out.
    delivered = in_taxi & (stand == dest)
    left_at_stand = in_taxi & (stand >= 0) & ~delivered
    dropped_loc = np.where(delivered, dest, np.where(left_at_stand, stand, pass_loc))
    next_state[:, DROPOFF, :] = encode(rows, cols, dropped_loc, dest)[:, None]
    reward[:, DROPOFF, :] = np.where(delivered, 20.0, np.where(left_at_stand, -1.0, -10.0))[:, None]
    terminated[:, DROPOFF, :] = delivered[:, None]
    probs[:, PICKUP:, 0] = 1.0

    initial = ((pass_loc < IN_TAXI) & (pass_loc != dest)).astype(np.float32)
    return TransitionTable(
        probs=jnp.asarray(probs),
        next_state=jnp.asarray(next_state, jnp.int32),
        reward=jnp.asarray(reward),
        terminated=jnp.asarray(terminated),
        success=jnp.asarray(terminated),
        initial=jnp.asarray(initial / initial.sum()),
    )


def action_masks() -> np.ndarray:
    """[500, 6] int8: Gymnasium's `action_mask(s)` for every state (1 = the action changes s)."""
    east, west = _open_sides()
    rows, cols, pass_loc, _ = decode(np.arange(N_STATES))
    stand = _stand_index(rows, cols)
    mask = np.stack(
        [
            rows < N_ROWS - 1,
            rows > 0,
            east[rows, cols],
            west[rows, cols],
            (pass_loc < IN_TAXI) & (stand == pass_loc),
            (pass_loc == IN_TAXI) & (stand >= 0),
        ],
        axis=1,
    )
    return mask.astype(np.int8)


@struct.dataclass
class TaxiState(TabularState):
    """Taxi state; `fickle_pending` (bool scalar): the passenger may still change destination."""

    fickle_pending: jax.Array


@struct.dataclass
class TaxiParams(TabularParams):
    """Taxi params; `fickle_probability` (float32 scalar) is drawn against at every reset."""

    fickle_probability: jax.Array


class Taxi(TabularEnv):
    """Gymnasium's Taxi-v4 with its `is_rainy` / `fickle_passenger` options and a time limit.

    `info["action_mask"]` (int8 [6]) is Gymnasium's mask for the returned observation.
    """

    penalty_rewards = (-10.0,)

    def __init__(
        self,
        is_rainy: bool = False,
        fickle_passenger: bool = False,
        rainy_probability: float = 0.8,
        fickle_probability: float = 0.3,
        max_episode_steps: int | None = 200,
    ):
        self.is_rainy = check_flag("is_rainy", is_rainy)
        self.fickle_passenger = check_flag("fickle_passenger", fickle_passenger)
        self.rainy_probability = check_probability("rainy_probability", rainy_probability)
        self.fickle_probability = check_probability("fickle_probability", fickle_probability)
        self.noise_size = 4 if self.fickle_passenger else 2
        self.table_is_exact = not self.fickle_passenger
        given = {
            "is_rainy": self.is_rainy,
            "fickle_passenger": self.fickle_passenger,
            "rainy_probability": self.rainy_probability,
            "fickle_probability": self.fickle_probability,
        }
        defaults = {"is_rainy": False, "fickle_passenger": False, "rainy_probability": 0.8, "fickle_probability": 0.3}
        kwargs = {k: v for k, v in given.items() if v != defaults[k]}
        max_steps = check_max_steps(max_episode_steps)
        if max_steps != 200:
            kwargs["max_episode_steps"] = max_steps
        spec = EnvSpec("Taxi-v4", N_ACTIONS, N_STATES, max_steps=max_steps, reward_threshold=8.0, kwargs=kwargs)
        super().__init__(spec, build_table(self.is_rainy, self.rainy_probability))
        self._action_masks = jnp.asarray(action_masks())

    def grid_layout(self) -> dict:
        """How the states lie on the 5 x 5 grid, for plots: the taxi's position is part of the state
        (see `FrozenLake.grid_layout`; `taxi` marks the decoding plots do)."""
        return {"shape": (5, 5), "moves": ("down", "up", "right", "left", "P", "D"), "taxi": True}

    @property
    def default_params(self) -> TaxiParams:
        """The table, the time limit and the fickle probability the env was made with."""
        base = super().default_params
        fields = {name: getattr(base, name) for name in base.__dataclass_fields__}
        return TaxiParams(**fields, fickle_probability=jnp.float32(self.fickle_probability))

    def reset_env(self, noise: jax.Array, params: TabularParams) -> TaxiState:
        """Start state from `noise[-1]`; a fickle passenger with probability p from `noise[2]`."""
        start = categorical_sample(params.initial_cdf, noise[-1])
        pending = jnp.bool_(False)
        if self.fickle_passenger:
            pending = noise[2] < getattr(params, "fickle_probability", self.fickle_probability)
        return TaxiState(state=start, time=jnp.int32(0), fickle_pending=pending)

    def step_env(self, noise: jax.Array, state: TaxiState, action, params: TabularParams):
        """Table step, then the fickle passenger's destination change (from `noise[1]`)."""
        moved, reward, terminated, success = super().step_env(noise, state, action, params)
        if not self.fickle_passenger:
            return moved, reward, terminated, success
        row, col, pass_loc, dest = decode(state.state)
        new_row, new_col, new_pass_loc, _ = decode(moved.state)
        changes = state.fickle_pending & (pass_loc == IN_TAXI) & ((new_row != row) | (new_col != col))
        # Index among the three other destinations, in increasing order.
        choice = jnp.minimum(jnp.floor(noise[1] * 3).astype(jnp.int32), 2)
        new_dest = choice + (choice >= dest)
        new_state = jnp.where(changes, encode(new_row, new_col, new_pass_loc, new_dest), moved.state)
        moved = moved.replace(state=new_state, fickle_pending=state.fickle_pending & ~changes)
        return moved, reward, terminated, success

    def info_for(self, state) -> dict:
        """`action_mask` (int8 [6]) for the observation in `state`."""
        return {"action_mask": self._action_masks[state.state]}
