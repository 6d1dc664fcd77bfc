"""MountainCar: Gymnasium's MountainCar-v0 (Moore's under-powered car in a valley) as a JAX env.

State `(position, velocity)` on the track `y = sin(3 x)` (units of the original problem: position
in [-1.2, 0.6], velocity in [-0.07, 0.07] per step); actions 0 push left, 1 coast, 2 push right.
Reward -1 every step; the episode ends (a success) when position >= 0.5 and velocity >=
`goal_velocity`. Hitting the left wall stops the car.

Noise of one step (`noise_size`): the uniform of the start position on auto-reset.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.envs._checks import check_max_steps, check_real
from qlearn.envs.core import EnvSpec, NativeEnv, time_limit, uniform_between

MIN_POSITION, MAX_POSITION, MAX_SPEED, GOAL_POSITION = -1.2, 0.6, 0.07, 0.5
# Gymnasium's observation_space bounds (float32).
OBS_LOW = tuple(float(v) for v in np.float32([MIN_POSITION, -MAX_SPEED]))
OBS_HIGH = tuple(float(v) for v in np.float32([MAX_POSITION, MAX_SPEED]))


@struct.dataclass
class MountainCarState:
    """position and velocity (float scalars); time: int32 steps taken in the episode."""

    position: jax.Array
    velocity: jax.Array
    time: jax.Array


@struct.dataclass
class MountainCarParams:
    """Track constants (float scalars) and the int32 time limit `max_steps`."""

    min_position: jax.Array
    max_position: jax.Array
    max_speed: jax.Array
    goal_position: jax.Array
    goal_velocity: jax.Array
    force: jax.Array
    gravity: jax.Array
    max_steps: jax.Array


class MountainCar(NativeEnv):
    """Gymnasium's MountainCar-v0 with its `goal_velocity` option and a time limit."""

    noise_size = 1

    def __init__(self, goal_velocity: float = 0.0, max_episode_steps: int | None = 200):
        self.goal_velocity = check_real("goal_velocity", goal_velocity, "0.0")
        max_steps = check_max_steps(max_episode_steps)
        kwargs = {"goal_velocity": self.goal_velocity} if self.goal_velocity != 0 else {}
        if max_steps != 200:
            kwargs["max_episode_steps"] = max_steps
        self.spec = EnvSpec("MountainCar-v0", 3, obs_shape=(2,), max_steps=max_steps, reward_threshold=-110.0,
                            kwargs=kwargs, obs_low=OBS_LOW, obs_high=OBS_HIGH)

    @property
    def default_params(self) -> MountainCarParams:
        """Gymnasium's constants, `goal_velocity` and `spec.max_steps`."""
        return MountainCarParams(
            min_position=jnp.asarray(MIN_POSITION), max_position=jnp.asarray(MAX_POSITION),
            max_speed=jnp.asarray(MAX_SPEED), goal_position=jnp.asarray(GOAL_POSITION),
            goal_velocity=jnp.asarray(self.goal_velocity), force=jnp.asarray(0.001),
            gravity=jnp.asarray(0.0025), max_steps=time_limit(self.spec.max_steps),
        )

    def reset_env(self, noise: jax.Array, params: MountainCarParams) -> MountainCarState:
        """Position uniform in [-0.6, -0.4] from `noise[0]`, at rest."""
        position = uniform_between(noise[0], -0.6, -0.4)
        return MountainCarState(position=position, velocity=jnp.zeros_like(position), time=jnp.int32(0))

    def step_env(self, noise: jax.Array, state: MountainCarState, action, params: MountainCarParams):
        """Push, gravity along the slope, speed and track limits: `(state, reward, term, success)`."""
        p = params
        velocity = state.velocity + (action - 1) * p.force + jnp.cos(3 * state.position) * (-p.gravity)
        velocity = jnp.clip(velocity, -p.max_speed, p.max_speed)
        position = jnp.clip(state.position + velocity, p.min_position, p.max_position)
        velocity = jnp.where((position == p.min_position) & (velocity < 0), 0.0, velocity)
        moved = state.replace(position=position, velocity=velocity)
        terminated = self.is_terminated(moved, params)
        return moved, jnp.float32(-1.0), terminated, terminated

    def is_terminated(self, state: MountainCarState, params: MountainCarParams) -> jax.Array:
        """The car reached the flag at `goal_position` with at least `goal_velocity`."""
        return (state.position >= params.goal_position) & (state.velocity >= params.goal_velocity)

    def observe(self, state: MountainCarState) -> jax.Array:
        """float32 [2]: position, velocity."""
        return jnp.stack([state.position, state.velocity]).astype(jnp.float32)
