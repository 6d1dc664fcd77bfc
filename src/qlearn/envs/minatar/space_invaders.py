"""MinAtar Space Invaders: a cannon on the bottom row shoots at a block of aliens moving side to side.

+1 per alien shot. The aliens step sideways every `move_interval` steps (sooner as fewer remain),
and down one row when they reach a side; the nearest alien shoots every 10 steps. The episode ends
when an enemy bullet or an alien reaches the cannon, or the aliens reach the bottom row at a side.
A cleared wave is replaced by a new one; with the difficulty ramp each new wave moves one step
sooner (down to every 6 steps). The cannon fires at most once every 5 steps. Channels: cannon,
alien, alien_left, alien_right (the aliens again by their direction), friendly bullet, enemy bullet.

Noise of one step: [sticky action]; the game itself draws nothing.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.envs.minatar.game import GRID, MinAtarGame, MinAtarParams, letter

SHOT_COOL_DOWN = 5
ENEMY_MOVE_INTERVAL = 12
ENEMY_SHOT_INTERVAL = 10
FASTEST_MOVE_INTERVAL = 6


@struct.dataclass
class SpaceInvadersState:
    """Maps [10, 10] bool: aliens, friendly and enemy bullets. pos: the cannon's column; alien_dir:
    -1 or +1; the timers and move_interval (int32 steps), ramp_index; last_action, time: int32."""

    pos: jax.Array
    aliens: jax.Array
    friendly: jax.Array
    enemy: jax.Array
    alien_dir: jax.Array
    move_interval: jax.Array
    move_timer: jax.Array
    shot_timer: jax.Array
    alien_shot_timer: jax.Array
    ramp_index: jax.Array
    last_action: jax.Array
    time: jax.Array


def first_wave() -> jax.Array:
    """[10, 10] bool: rows 0..3, columns 2..7."""
    rows, cols = jnp.arange(GRID)[:, None], jnp.arange(GRID)[None, :]
    return (rows < 4) & (cols >= 2) & (cols < 8)


def shift_rows(cells: jax.Array, by: int) -> jax.Array:
    """`np.roll(cells, by, axis=0)` with the row that came in emptied (bullets leave the screen)."""
    rolled = jnp.roll(cells, by, axis=0)
    return rolled.at[0 if by > 0 else GRID - 1].set(False)


def nearest_alien(aliens: jax.Array, pos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(row, column) of the lowest alien in the column nearest `pos` (ties: the left one)."""
    cols = jnp.arange(GRID)
    occupied = aliens.any(axis=0)
    col = jnp.argmin(jnp.where(occupied, jnp.abs(cols - pos) * GRID + cols, 4 * GRID * GRID))
    row = GRID - 1 - jnp.argmax(aliens[::-1, col])
    return row, col


class SpaceInvaders(MinAtarGame):
    """MinAtar's Space Invaders (`MinAtar/SpaceInvaders-v1`: no-op, left, right, fire)."""

    game_id = "MinAtar/SpaceInvaders-v1"
    minimal_actions = ("n", "l", "r", "f")
    channels = ("cannon", "alien", "alien_left", "alien_right", "friendly_bullet", "enemy_bullet")

    def reset_game(self, noise: jax.Array, params: MinAtarParams) -> SpaceInvadersState:
        """The cannon at column 5, the first wave moving left."""
        del noise
        empty = jnp.zeros((GRID, GRID), bool)
        return SpaceInvadersState(pos=jnp.int32(5), aliens=first_wave(), friendly=empty, enemy=empty,
                                  alien_dir=jnp.int32(-1), move_interval=jnp.int32(ENEMY_MOVE_INTERVAL),
                                  move_timer=jnp.int32(ENEMY_MOVE_INTERVAL), shot_timer=jnp.int32(0),
                                  alien_shot_timer=jnp.int32(ENEMY_SHOT_INTERVAL), ramp_index=jnp.int32(0),
                                  last_action=jnp.int32(0), time=jnp.int32(0))

    def step_game(self, noise: jax.Array, state: SpaceInvadersState, action, params: MinAtarParams):
        """Fire or move, the bullets, the aliens, their shot, the hits, the timers, a new wave."""
        del noise
        s = state
        fires = (action == letter("f")) & (s.shot_timer == 0)
        friendly = s.friendly.at[GRID - 1, s.pos].set(s.friendly[GRID - 1, s.pos] | fires)
        shot_timer = jnp.where(fires, SHOT_COOL_DOWN, s.shot_timer)
        pos = jnp.where(action == letter("l"), jnp.maximum(0, s.pos - 1),
                        jnp.where(action == letter("r"), jnp.minimum(GRID - 1, s.pos + 1), s.pos))
        friendly = shift_rows(friendly, -1)
        enemy = shift_rows(s.enemy, 1)
        terminated = enemy[GRID - 1, pos] | s.aliens[GRID - 1, pos]

        moves = s.move_timer == 0
        turns = moves & ((s.aliens[:, 0].any() & (s.alien_dir < 0)) | (s.aliens[:, GRID - 1].any() & (s.alien_dir > 0)))
        terminated = terminated | (turns & s.aliens[GRID - 1].any())
        sideways = jnp.where(s.alien_dir < 0, jnp.roll(s.aliens, -1, axis=1), jnp.roll(s.aliens, 1, axis=1))
        aliens = jnp.where(turns, jnp.roll(s.aliens, 1, axis=0), jnp.where(moves, sideways, s.aliens))
        alien_dir = jnp.where(turns, -s.alien_dir, s.alien_dir)
        move_timer = jnp.where(moves, jnp.minimum(s.aliens.sum(), s.move_interval), s.move_timer)
        terminated = terminated | (moves & aliens[GRID - 1, pos])

        shoots = s.alien_shot_timer == 0
        row, col = nearest_alien(aliens, pos)
        enemy = enemy.at[row, col].set(enemy[row, col] | shoots)
        alien_shot_timer = jnp.where(shoots, ENEMY_SHOT_INTERVAL, s.alien_shot_timer)

        kills = aliens & friendly
        aliens, friendly = aliens & ~kills, friendly & ~kills
        cleared = ~aliens.any()
        faster = cleared & params.ramping & (s.move_interval > FASTEST_MOVE_INTERVAL)
        next_state = s.replace(
            pos=pos, aliens=aliens | (cleared & first_wave()), friendly=friendly, enemy=enemy, alien_dir=alien_dir,
            move_interval=s.move_interval - faster, move_timer=move_timer - 1,
            shot_timer=shot_timer - (shot_timer > 0), alien_shot_timer=alien_shot_timer - 1,
            ramp_index=s.ramp_index + faster)
        return next_state, kills.sum(), terminated

    def observe(self, state: SpaceInvadersState) -> jax.Array:
        """bool-valued float32 [10, 10, 6]: cannon, alien, alien_left, alien_right, friendly and enemy bullets."""
        aliens = state.aliens.astype(jnp.float32)
        left = state.alien_dir < 0
        cannon = jnp.zeros((GRID, GRID), jnp.float32).at[GRID - 1, state.pos].set(1.0)
        return jnp.stack([cannon, aliens, jnp.where(left, aliens, 0.0), jnp.where(left, 0.0, aliens),
                          state.friendly.astype(jnp.float32), state.enemy.astype(jnp.float32)], axis=-1)
