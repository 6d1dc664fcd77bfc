"""CartPole: Gymnasium's CartPole-v1 (Barto, Sutton & Anderson's cart-pole) as a functional JAX env.

State `(x [m], x_dot [m/s], theta [rad], theta_dot [rad/s])`; action 0 pushes the cart left and 1
right with `force_mag` newtons for one Euler step of `tau` seconds. The episode ends when
|x| > 2.4 m or |theta| > 12 degrees. Reward +1 every step, the last included (with
`sutton_barto_reward`: 0, and -1 on the step that falls). `info["success"]`: the time limit was
reached without falling.

Noise of one step (`noise_size`): the 4 uniforms of the start state on auto-reset.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.envs._checks import check_flag, check_max_steps
from qlearn.envs.core import EnvSpec, NativeEnv, time_limit, uniform_between

X_THRESHOLD = 2.4
THETA_THRESHOLD = 12 * 2 * math.pi / 360
RESET_BOUND = 0.05
# Gymnasium's observation_space bounds (float32): twice the termination bounds, velocities free.
OBS_HIGH = tuple(float(v) for v in np.float32([X_THRESHOLD * 2, np.inf, THETA_THRESHOLD * 2, np.inf]))


@struct.dataclass
class CartPoleState:
    """Cart position x [m], velocity x_dot [m/s], pole angle theta [rad] (0 upright), angular
    velocity theta_dot [rad/s]: float scalars; time: int32 steps taken in the episode."""

    x: jax.Array
    x_dot: jax.Array
    theta: jax.Array
    theta_dot: jax.Array
    time: jax.Array


@struct.dataclass
class CartPoleParams:
    """Physics constants (float scalars, SI units) and the int32 time limit `max_steps`."""

    gravity: jax.Array
    masscart: jax.Array
    masspole: jax.Array
    length: jax.Array  # half the pole's length [m]
    force_mag: jax.Array
    tau: jax.Array  # seconds per step
    theta_threshold: jax.Array
    x_threshold: jax.Array
    sutton_barto_reward: jax.Array  # bool
    max_steps: jax.Array


class CartPole(NativeEnv):
    """Gymnasium's CartPole-v1 with its `sutton_barto_reward` option and a time limit."""

    noise_size = 4

    def __init__(self, sutton_barto_reward: bool = False, max_episode_steps: int | None = 500):
        self.sutton_barto_reward = check_flag("sutton_barto_reward", sutton_barto_reward)
        max_steps = check_max_steps(max_episode_steps)
        kwargs = {"sutton_barto_reward": True} if self.sutton_barto_reward else {}
        if max_steps != 500:
            kwargs["max_episode_steps"] = max_steps
        self.spec = EnvSpec("CartPole-v1", 2, obs_shape=(4,), max_steps=max_steps, reward_threshold=475.0,
                            kwargs=kwargs, obs_low=tuple(-v for v in OBS_HIGH), obs_high=OBS_HIGH)

    @property
    def default_params(self) -> CartPoleParams:
        """Gymnasium's constants and `spec.max_steps`."""
        return CartPoleParams(
            gravity=jnp.asarray(9.8), masscart=jnp.asarray(1.0), masspole=jnp.asarray(0.1),
            length=jnp.asarray(0.5), force_mag=jnp.asarray(10.0), tau=jnp.asarray(0.02),
            theta_threshold=jnp.asarray(THETA_THRESHOLD), x_threshold=jnp.asarray(X_THRESHOLD),
            sutton_barto_reward=jnp.asarray(self.sutton_barto_reward), max_steps=time_limit(self.spec.max_steps),
        )

    def reset_env(self, noise: jax.Array, params: CartPoleParams) -> CartPoleState:
        """All four state variables uniform in [-0.05, 0.05] from `noise[:4]`."""
        x, x_dot, theta, theta_dot = uniform_between(noise[:4], -RESET_BOUND, RESET_BOUND)
        return CartPoleState(x=x, x_dot=x_dot, theta=theta, theta_dot=theta_dot, time=jnp.int32(0))

    def step_env(self, noise: jax.Array, state: CartPoleState, action, params: CartPoleParams):
        """One Euler step of the cart-pole equations: `(state, reward, terminated, success)`."""
        p = params
        force = jnp.where(action == 1, p.force_mag, -p.force_mag)
        cos_theta, sin_theta = jnp.cos(state.theta), jnp.sin(state.theta)
        total_mass = p.masspole + p.masscart
        polemass_length = p.masspole * p.length
        temp = (force + polemass_length * state.theta_dot**2 * sin_theta) / total_mass
        theta_acc = (p.gravity * sin_theta - cos_theta * temp) / (
            p.length * (4.0 / 3.0 - p.masspole * cos_theta**2 / total_mass))
        x_acc = temp - polemass_length * theta_acc * cos_theta / total_mass
        moved = state.replace(
            x=state.x + p.tau * state.x_dot,
            x_dot=state.x_dot + p.tau * x_acc,
            theta=state.theta + p.tau * state.theta_dot,
            theta_dot=state.theta_dot + p.tau * theta_acc,
        )
        terminated = self.is_terminated(moved, params)
        sutton_barto = jnp.where(terminated, -1.0, 0.0)
        reward = jnp.where(p.sutton_barto_reward, sutton_barto, 1.0).astype(jnp.float32)
        success = ~terminated & (state.time + 1 >= p.max_steps)
        return moved, reward, terminated, success

    def is_terminated(self, state: CartPoleState, params: CartPoleParams) -> jax.Array:
        """The cart left [-2.4, 2.4] m or the pole tilted past 12 degrees."""
        return (jnp.abs(state.x) > params.x_threshold) | (jnp.abs(state.theta) > params.theta_threshold)

    def observe(self, state: CartPoleState) -> jax.Array:
        """float32 [4]: x, x_dot, theta, theta_dot."""
        return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot]).astype(jnp.float32)
