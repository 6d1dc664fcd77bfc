"""MinAtar Freeway: a chicken crosses eight lanes of cars, from the bottom row to the top.

+1 per crossing, after which the chicken starts again at the bottom and the cars get new speeds.
A car that meets the chicken sends it back to the bottom. The chicken moves at most once every 3
steps; the game ends after 2,500 steps. Each car moves one cell every |speed| + 1 steps (speed 1
to 5, either direction), wrapping around. Channels: chicken, car, and one trail channel per speed.
No difficulty ramp.

Noise of one step: [sticky action, 8 speeds and 8 directions on a crossing, 8 speeds and 8
directions at reset].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.envs.minatar.game import GRID, MinAtarGame, MinAtarParams, letter

CARS = 8  # one per lane, rows 1..8
PLAYER_SPEED = 3
TIME_LIMIT = 2500
CHICKEN_X = 4


@struct.dataclass
class FreewayState:
    """Per car [8] int32: x, timer (steps until it moves), speed (signed: + moves right); the car
    of lane i is on row i + 1. pos: the chicken's row; move_timer, terminate_timer: int32 steps;
    last_action, time: int32."""

    car_x: jax.Array
    car_timer: jax.Array
    car_speed: jax.Array
    pos: jax.Array
    move_timer: jax.Array
    terminate_timer: jax.Array
    last_action: jax.Array
    time: jax.Array


def car_speeds(noise: jax.Array) -> jax.Array:
    """[8] signed speeds from 16 uniforms: `randint(1, 6, 8) * sign(rand(8) - 0.5)`."""
    speeds = 1 + jnp.floor(noise[:CARS] * 5).astype(jnp.int32)
    return speeds * jnp.sign(noise[CARS:2 * CARS] - 0.5).astype(jnp.int32)


class Freeway(MinAtarGame):
    """MinAtar's Freeway (`MinAtar/Freeway-v1`: no-op, up, down)."""

    game_id = "MinAtar/Freeway-v1"
    minimal_actions = ("n", "u", "d")
    channels = ("chicken", "car", "speed1", "speed2", "speed3", "speed4", "speed5")
    step_noise = 2 * CARS
    reset_noise = 2 * CARS

    def reset_game(self, noise: jax.Array, params: MinAtarParams) -> FreewayState:
        """Cars at the left edge with random speeds, the chicken at the bottom."""
        speed = car_speeds(noise)
        return FreewayState(car_x=jnp.zeros(CARS, jnp.int32), car_timer=jnp.abs(speed), car_speed=speed,
                            pos=jnp.int32(GRID - 1), move_timer=jnp.int32(PLAYER_SPEED),
                            terminate_timer=jnp.int32(TIME_LIMIT), last_action=jnp.int32(0), time=jnp.int32(0))

    def step_game(self, noise: jax.Array, state: FreewayState, action, params: MinAtarParams):
        """Move the chicken (a crossing scores and draws new speeds), then the cars, then the timers."""
        s = state
        ready = s.move_timer == 0
        up, down = ready & (action == letter("u")), ready & (action == letter("d"))
        move_timer = jnp.where(up | down, PLAYER_SPEED, s.move_timer)
        pos = jnp.where(up, jnp.maximum(0, s.pos - 1), jnp.where(down, jnp.minimum(GRID - 1, s.pos + 1), s.pos))
        crossed = pos == 0
        speed = jnp.where(crossed, car_speeds(noise), s.car_speed)
        timer = jnp.where(crossed, jnp.abs(speed), s.car_timer)
        pos = jnp.where(crossed, GRID - 1, pos)

        lanes = jnp.arange(1, CARS + 1)
        hit_before = (s.car_x == CHICKEN_X) & (lanes == pos)
        moves = timer == 0
        stepped = (s.car_x + jnp.where(speed > 0, 1, -1)) % GRID
        car_x = jnp.where(moves, stepped, s.car_x)
        hit_after = moves & (car_x == CHICKEN_X) & (lanes == pos)
        pos = jnp.where((hit_before | hit_after).any(), GRID - 1, pos)
        car_timer = jnp.where(moves, jnp.abs(speed), timer - 1)

        terminate_timer = s.terminate_timer - 1
        next_state = s.replace(car_x=car_x, car_timer=car_timer, car_speed=speed, pos=pos,
                               move_timer=move_timer - (move_timer > 0), terminate_timer=terminate_timer)
        return next_state, crossed.astype(jnp.float32), terminate_timer < 0

    def observe(self, state: FreewayState) -> jax.Array:
        """bool-valued float32 [10, 10, 7]: chicken, car, and each car's trail in its speed's channel."""
        lanes = jnp.arange(1, CARS + 1)
        cells = jnp.zeros((GRID, GRID, len(self.channels)), jnp.float32)
        cells = cells.at[state.pos, CHICKEN_X, 0].set(1.0)
        cells = cells.at[lanes, state.car_x, 1].set(1.0)
        back_x = (state.car_x + jnp.where(state.car_speed > 0, -1, 1)) % GRID
        trail = 1 + jnp.clip(jnp.abs(state.car_speed), 1, 5)
        return cells.at[lanes, back_x, trail].set(1.0)
