"""MinAtar Asterix: the player moves among eight rows of enemies and gold that cross the screen.

+1 per gold collected; the episode ends when the player meets an enemy. Every `spawn_speed`
steps an entity (gold with probability 1/3) enters a free row at the left or the right edge;
entities move every `move_speed` steps. With the difficulty ramp, every 100 steps the spawns
come one step sooner (down to every step) and, every other time, the entities move one step
faster. Channels: player, enemy, trail (the cell behind each entity), gold.

Noise of one step: [sticky action, a spawn's side, gold, row]; the start is fixed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.envs.minatar.game import GRID, MinAtarGame, MinAtarParams, letter

ROWS = 8  # entity rows 1..8, one entity at most per row
RAMP_INTERVAL = 100
INIT_SPAWN_SPEED = 10
INIT_MOVE_INTERVAL = 5


@struct.dataclass
class AsterixState:
    """player_x, player_y: int32 cell; entity rows [8] (row i is grid row i + 1): active, x (int32),
    rightward (moves right), gold; the timers and speeds (int32 steps) and ramp_index; last_action,
    time: int32."""

    player_x: jax.Array
    player_y: jax.Array
    active: jax.Array
    x: jax.Array
    rightward: jax.Array
    gold: jax.Array
    spawn_speed: jax.Array
    spawn_timer: jax.Array
    move_speed: jax.Array
    move_timer: jax.Array
    ramp_timer: jax.Array
    ramp_index: jax.Array
    last_action: jax.Array
    time: jax.Array


def free_row_at(free: jax.Array, u: jax.Array) -> jax.Array:
    """The floor(u * k)-th free row of [8] bool `free` (k of them free): `randint(len(options))`."""
    rank = jnp.floor(u * free.sum()).astype(jnp.int32)
    return jnp.argmax(free & (jnp.cumsum(free) - 1 == rank))


class Asterix(MinAtarGame):
    """MinAtar's Asterix (`MinAtar/Asterix-v1`: no-op, left, up, right, down)."""

    game_id = "MinAtar/Asterix-v1"
    minimal_actions = ("n", "l", "u", "r", "d")
    channels = ("player", "enemy", "trail", "gold")
    step_noise = 3

    def reset_game(self, noise: jax.Array, params: MinAtarParams) -> AsterixState:
        """The player at (5, 5), no entity, the timers at their start."""
        del noise
        no = jnp.zeros(ROWS, bool)
        return AsterixState(player_x=jnp.int32(5), player_y=jnp.int32(5), active=no, x=jnp.zeros(ROWS, jnp.int32),
                            rightward=no, gold=no, spawn_speed=jnp.int32(INIT_SPAWN_SPEED),
                            spawn_timer=jnp.int32(INIT_SPAWN_SPEED), move_speed=jnp.int32(INIT_MOVE_INTERVAL),
                            move_timer=jnp.int32(INIT_MOVE_INTERVAL), ramp_timer=jnp.int32(RAMP_INTERVAL),
                            ramp_index=jnp.int32(0), last_action=jnp.int32(0), time=jnp.int32(0))

    def step_game(self, noise: jax.Array, state: AsterixState, action, params: MinAtarParams):
        """Spawn, move the player, meet entities, move them, meet again, then the timers and the ramp."""
        s = self._spawn(noise, state)
        player_x = jnp.where(action == letter("l"), jnp.maximum(0, s.player_x - 1),
                             jnp.where(action == letter("r"), jnp.minimum(GRID - 1, s.player_x + 1), s.player_x))
        player_y = jnp.where(action == letter("u"), jnp.maximum(1, s.player_y - 1),
                             jnp.where(action == letter("d"), jnp.minimum(ROWS, s.player_y + 1), s.player_y))
        rows = jnp.arange(1, ROWS + 1)
        met = s.active & (s.x == player_x) & (rows == player_y)
        active = s.active & ~(met & s.gold)
        reward = (met & s.gold).sum()
        terminated = (met & ~s.gold).any()

        moves = s.move_timer == 0
        x = jnp.where(moves & active, s.x + jnp.where(s.rightward, 1, -1), s.x)
        active = active & ((x >= 0) & (x <= GRID - 1))
        met = moves & active & (x == player_x) & (rows == player_y)
        active = active & ~(met & s.gold)
        reward = reward + (met & s.gold).sum()
        terminated = terminated | (met & ~s.gold).any()
        move_timer = jnp.where(moves, s.move_speed, s.move_timer) - 1
        moved = s.replace(player_x=player_x, player_y=player_y, active=active, x=x, move_timer=move_timer,
                          spawn_timer=s.spawn_timer - 1)
        return self._ramp(moved, params), reward, terminated

    def _spawn(self, noise: jax.Array, s: AsterixState) -> AsterixState:
        """When the spawn timer is up: an entity in a free row (none when every row is taken)."""
        due = s.spawn_timer == 0
        from_left, gold = noise[0] < 1 / 2, noise[1] < 1 / 3
        free = ~s.active
        row = free_row_at(free, noise[2])
        spawns = due & free.any() & (jnp.arange(ROWS) == row)
        return s.replace(active=s.active | spawns, x=jnp.where(spawns, jnp.where(from_left, 0, GRID - 1), s.x),
                         rightward=jnp.where(spawns, from_left, s.rightward), gold=jnp.where(spawns, gold, s.gold),
                         spawn_timer=jnp.where(due, s.spawn_speed, s.spawn_timer))

    def _ramp(self, s: AsterixState, params: MinAtarParams) -> AsterixState:
        """Every 101st step of the ramp: spawns one step sooner, every other time moves one sooner."""
        ramping = params.ramping & ((s.spawn_speed > 1) | (s.move_speed > 1))
        counting = ramping & (s.ramp_timer >= 0)
        steps_up = ramping & (s.ramp_timer < 0)
        move_speed = jnp.where(steps_up & (s.move_speed > 1) & (s.ramp_index % 2 == 1), s.move_speed - 1, s.move_speed)
        spawn_speed = jnp.where(steps_up & (s.spawn_speed > 1), s.spawn_speed - 1, s.spawn_speed)
        ramp_timer = jnp.where(counting, s.ramp_timer - 1, jnp.where(steps_up, RAMP_INTERVAL, s.ramp_timer))
        return s.replace(move_speed=move_speed, spawn_speed=spawn_speed, ramp_timer=ramp_timer,
                         ramp_index=s.ramp_index + steps_up)

    def observe(self, state: AsterixState) -> jax.Array:
        """bool-valued float32 [10, 10, 4]: player, enemy, trail, gold."""
        rows = jnp.arange(1, ROWS + 1)
        cells = jnp.zeros((GRID, GRID, len(self.channels)), jnp.float32)
        cells = cells.at[state.player_y, state.player_x, 0].set(1.0)
        kind = jnp.where(state.gold, 3, 1)
        cells = cells.at[rows, state.x, kind].max(state.active.astype(jnp.float32), mode="drop")
        back_x = state.x + jnp.where(state.rightward, -1, 1)
        shown = state.active & (back_x >= 0) & (back_x <= GRID - 1)
        return cells.at[rows, jnp.clip(back_x, 0, GRID - 1), 2].max(shown.astype(jnp.float32))
