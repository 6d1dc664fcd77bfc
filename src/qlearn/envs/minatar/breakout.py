"""MinAtar Breakout: a paddle on the bottom row bounces a ball into three rows of bricks.

+1 per brick broken; when the ball reaches the bottom row with no brick left, three new rows
appear. The ball moves on diagonals; it bounces off walls and bricks, and off the paddle to the
left or right by the side it meets. The episode ends when the ball passes the paddle. Channels:
paddle, ball, trail (the ball's last cell, which shows its direction), brick. No difficulty ramp.

Noise of one step: [sticky action, the start side on reset (ball at the top-left going down-right
or at the top-right going down-left)].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.envs.minatar.game import GRID, MinAtarGame, MinAtarParams, letter

# Ball directions 0..3: up-left, up-right, down-right, down-left, as (dx, dy); y grows downwards.
DIRECTION_DX = jnp.asarray([-1, 1, 1, -1], jnp.int32)
DIRECTION_DY = jnp.asarray([-1, -1, 1, 1], jnp.int32)
# What a bounce does to a direction: off a side wall, off the top or a brick (or the paddle's
# middle), off the paddle's edge (the ball returns the way it came).
MIRROR_X = jnp.asarray([1, 0, 3, 2], jnp.int32)
MIRROR_Y = jnp.asarray([3, 2, 1, 0], jnp.int32)
REVERSE = jnp.asarray([2, 3, 0, 1], jnp.int32)
BRICK_ROWS = (1, 4)
START_ROW = 3


@struct.dataclass
class BreakoutState:
    """Cells are int32 (x column, y row, 0..9). ball_dir: int32 0..3; bricks: [10, 10] bool;
    strike: bool, the ball broke a brick last step (it breaks none this step); last_action: int32
    letter index; time: int32 steps in the episode."""

    ball_x: jax.Array
    ball_y: jax.Array
    ball_dir: jax.Array
    paddle: jax.Array
    last_x: jax.Array
    last_y: jax.Array
    bricks: jax.Array
    strike: jax.Array
    last_action: jax.Array
    time: jax.Array


def full_wall() -> jax.Array:
    """[10, 10] bool: the three rows of bricks a game starts with."""
    return (jnp.arange(GRID)[:, None] >= BRICK_ROWS[0]) & (jnp.arange(GRID)[:, None] < BRICK_ROWS[1]) & jnp.ones(
        (GRID, GRID), bool)


class Breakout(MinAtarGame):
    """MinAtar's Breakout (`MinAtar/Breakout-v1`: no-op, left, right)."""

    game_id = "MinAtar/Breakout-v1"
    minimal_actions = ("n", "l", "r")
    channels = ("paddle", "ball", "trail", "brick")
    reset_noise = 1

    def reset_game(self, noise: jax.Array, params: MinAtarParams) -> BreakoutState:
        """The ball on row 3 at the left wall going down-right, or at the right wall going down-left
        (`random.choice(2)`: noise[0] below 1/2 is the left)."""
        right = noise[0] >= 0.5
        ball_x = jnp.where(right, GRID - 1, 0).astype(jnp.int32)
        ball_y = jnp.int32(START_ROW)
        return BreakoutState(ball_x=ball_x, ball_y=ball_y, ball_dir=jnp.where(right, 3, 2).astype(jnp.int32),
                             paddle=jnp.int32(4), last_x=ball_x, last_y=ball_y, bricks=full_wall(),
                             strike=jnp.bool_(False), last_action=jnp.int32(0), time=jnp.int32(0))

    def step_game(self, noise: jax.Array, state: BreakoutState, action, params: MinAtarParams):
        """Move the paddle, then the ball (walls, top, bricks, bottom row in the package's order)."""
        s = state
        paddle = jnp.where(action == letter("l"), jnp.maximum(0, s.paddle - 1),
                           jnp.where(action == letter("r"), jnp.minimum(GRID - 1, s.paddle + 1), s.paddle))
        new_x = s.ball_x + DIRECTION_DX[s.ball_dir]
        new_y = s.ball_y + DIRECTION_DY[s.ball_dir]
        off_side = (new_x < 0) | (new_x > GRID - 1)
        new_x = jnp.clip(new_x, 0, GRID - 1)
        direction = jnp.where(off_side, MIRROR_X[s.ball_dir], s.ball_dir)

        off_top = new_y < 0
        into_brick = ~off_top & s.bricks[jnp.clip(new_y, 0, GRID - 1), new_x]
        breaks = into_brick & ~s.strike
        on_bottom = ~off_top & ~into_brick & (new_y == GRID - 1)
        # the wall comes back when the ball reaches the bottom row with no brick left
        row = jnp.clip(new_y, 0, GRID - 1)
        bricks = s.bricks.at[row, new_x].set(s.bricks[row, new_x] & ~breaks)
        bricks = jnp.where(on_bottom & ~bricks.any(), full_wall(), bricks)
        paddle_middle = on_bottom & (s.ball_x == paddle)
        paddle_edge = on_bottom & ~paddle_middle & (new_x == paddle)
        direction = jnp.where(off_top | breaks | paddle_middle, MIRROR_Y[direction],
                              jnp.where(paddle_edge, REVERSE[direction], direction))
        new_y = jnp.where(off_top, 0, jnp.where(breaks | paddle_middle | paddle_edge, s.ball_y, new_y))
        terminated = on_bottom & ~paddle_middle & ~paddle_edge
        next_state = s.replace(ball_x=new_x, ball_y=new_y, ball_dir=direction, paddle=paddle, last_x=s.ball_x,
                               last_y=s.ball_y, bricks=bricks, strike=into_brick)
        return next_state, breaks.astype(jnp.float32), terminated

    def observe(self, state: BreakoutState) -> jax.Array:
        """float32 [10, 10, 4]: paddle, ball, trail, brick (1 where present)."""
        cells = jnp.zeros((GRID, GRID, len(self.channels)), jnp.float32)
        cells = cells.at[GRID - 1, state.paddle, 0].set(1.0)
        cells = cells.at[state.ball_y, state.ball_x, 1].set(1.0)
        cells = cells.at[state.last_y, state.last_x, 2].set(1.0)
        return cells.at[:, :, 3].set(state.bricks.astype(jnp.float32))
