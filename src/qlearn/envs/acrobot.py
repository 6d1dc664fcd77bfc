"""Acrobot: Gymnasium's Acrobot-v1 (Sutton's two-link underactuated pendulum) as a JAX env.

State `(theta1, theta2 [rad], dtheta1, dtheta2 [rad/s])`, both links hanging down at 0; actions
0, 1, 2 apply torque -1, 0, +1 N m at the joint between the links. One step integrates the
equations of Sutton & Barto's book ("book" dynamics) over `dt` = 0.2 s with one RK4 step, wraps
the angles into [-pi, pi] and clips the velocities to 4 pi and 9 pi. The episode ends (a
success) when the free end is more than one link length above the pivot. Reward -1 per step, 0
on the step that ends it. Observation `(cos theta1, sin theta1, cos theta2, sin theta2, dtheta1,
dtheta2)`.

Noise of one step (`noise_size`): [0:4] the start state on auto-reset, [4] the torque noise
(uniform in +-`torque_noise_max`, 0 by default as in Gymnasium).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qlearn.envs._checks import check_max_steps
from qlearn.envs.core import EnvSpec, NativeEnv, time_limit, uniform_between

MAX_VEL_1, MAX_VEL_2 = 4 * math.pi, 9 * math.pi
TORQUES = (-1.0, 0.0, 1.0)
# Gymnasium's observation_space bounds (float32).
OBS_HIGH = tuple(float(v) for v in np.float32([1.0, 1.0, 1.0, 1.0, MAX_VEL_1, MAX_VEL_2]))


@struct.dataclass
class AcrobotState:
    """Joint angles theta1, theta2 [rad] and velocities dtheta1, dtheta2 [rad/s] (float scalars);
    time: int32 steps taken in the episode."""

    theta1: jax.Array
    theta2: jax.Array
    dtheta1: jax.Array
    dtheta2: jax.Array
    time: jax.Array


@struct.dataclass
class AcrobotParams:
    """Gymnasium's class constants (float scalars, SI units) and the int32 time limit `max_steps`."""

    dt: jax.Array
    link_length_1: jax.Array
    link_mass_1: jax.Array
    link_mass_2: jax.Array
    link_com_pos_1: jax.Array
    link_com_pos_2: jax.Array
    link_moi: jax.Array
    max_vel_1: jax.Array
    max_vel_2: jax.Array
    torques: jax.Array  # [3] torque of each action
    torque_noise_max: jax.Array
    max_steps: jax.Array


def wrap(x: jax.Array, low: float, high: float) -> jax.Array:
    """`x` shifted by whole periods `high - low` into [low, high] (Gymnasium's `wrap` loops)."""
    period = high - low
    above = x - period * jnp.ceil((x - high) / period)
    below = x + period * jnp.ceil((low - x) / period)
    return jnp.where(x > high, above, jnp.where(x < low, below, x))


def dsdt(s: jax.Array, torque: jax.Array, p: AcrobotParams) -> jax.Array:
    """[4] time derivative of `s` [4] under `torque` (the book's equations of motion)."""
    m1, m2, l1, lc1, lc2 = p.link_mass_1, p.link_mass_2, p.link_length_1, p.link_com_pos_1, p.link_com_pos_2
    i1 = i2 = p.link_moi
    g = 9.8
    theta1, theta2, dtheta1, dtheta2 = s
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * jnp.cos(theta2)) + i1 + i2
    d2 = m2 * (lc2**2 + l1 * lc2 * jnp.cos(theta2)) + i2
    phi2 = m2 * lc2 * g * jnp.cos(theta1 + theta2 - math.pi / 2.0)
    phi1 = (-m2 * l1 * lc2 * dtheta2**2 * jnp.sin(theta2)
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * jnp.sin(theta2)
            + (m1 * lc1 + m2 * l1) * g * jnp.cos(theta1 - math.pi / 2) + phi2)
    ddtheta2 = (torque + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * jnp.sin(theta2) - phi2) / (
        m2 * lc2**2 + i2 - d2**2 / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return jnp.stack([dtheta1, dtheta2, ddtheta1, ddtheta2])


def rk4(s: jax.Array, torque: jax.Array, p: AcrobotParams) -> jax.Array:
    """`s` [4] after one classic Runge-Kutta step of `p.dt` seconds (Gymnasium's `rk4`)."""
    half = p.dt / 2.0
    k1 = dsdt(s, torque, p)
    k2 = dsdt(s + half * k1, torque, p)
    k3 = dsdt(s + half * k2, torque, p)
    k4 = dsdt(s + p.dt * k3, torque, p)
    return s + p.dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


class Acrobot(NativeEnv):
    """Gymnasium's Acrobot-v1 with a time limit (`torque_noise_max` lives in the params)."""

    noise_size = 5

    def __init__(self, max_episode_steps: int | None = 500):
        max_steps = check_max_steps(max_episode_steps)
        kwargs = {} if max_steps == 500 else {"max_episode_steps": max_steps}
        self.spec = EnvSpec("Acrobot-v1", 3, obs_shape=(6,), max_steps=max_steps, reward_threshold=-100.0,
                            kwargs=kwargs, obs_low=tuple(-v for v in OBS_HIGH), obs_high=OBS_HIGH)

    @property
    def default_params(self) -> AcrobotParams:
        """Gymnasium's constants (no torque noise) and `spec.max_steps`."""
        return AcrobotParams(
            dt=jnp.asarray(0.2), link_length_1=jnp.asarray(1.0), link_mass_1=jnp.asarray(1.0),
            link_mass_2=jnp.asarray(1.0), link_com_pos_1=jnp.asarray(0.5), link_com_pos_2=jnp.asarray(0.5),
            link_moi=jnp.asarray(1.0), max_vel_1=jnp.asarray(MAX_VEL_1), max_vel_2=jnp.asarray(MAX_VEL_2),
            torques=jnp.asarray(TORQUES), torque_noise_max=jnp.asarray(0.0), max_steps=time_limit(self.spec.max_steps),
        )

    def reset_env(self, noise: jax.Array, params: AcrobotParams) -> AcrobotState:
        """All four state variables uniform in [-0.1, 0.1] from `noise[:4]`."""
        theta1, theta2, dtheta1, dtheta2 = uniform_between(noise[:4], -0.1, 0.1)
        return AcrobotState(theta1=theta1, theta2=theta2, dtheta1=dtheta1, dtheta2=dtheta2, time=jnp.int32(0))

    def step_env(self, noise: jax.Array, state: AcrobotState, action, params: AcrobotParams):
        """Torque of `action` (plus noise from `noise[4]`), one RK4 step: `(state, r, term, success)`."""
        p = params
        torque = p.torques[action] + uniform_between(noise[4], -p.torque_noise_max, p.torque_noise_max)
        s = rk4(jnp.stack([state.theta1, state.theta2, state.dtheta1, state.dtheta2]), torque, p)
        moved = state.replace(
            theta1=wrap(s[0], -math.pi, math.pi),
            theta2=wrap(s[1], -math.pi, math.pi),
            dtheta1=jnp.clip(s[2], -p.max_vel_1, p.max_vel_1),
            dtheta2=jnp.clip(s[3], -p.max_vel_2, p.max_vel_2),
        )
        terminated = self.is_terminated(moved, params)
        reward = jnp.where(terminated, 0.0, -1.0).astype(jnp.float32)
        return moved, reward, terminated, terminated

    def is_terminated(self, state: AcrobotState, params: AcrobotParams) -> jax.Array:
        """The free end is more than one link length above the pivot."""
        return -jnp.cos(state.theta1) - jnp.cos(state.theta2 + state.theta1) > 1.0

    def observe(self, state: AcrobotState) -> jax.Array:
        """float32 [6]: cos theta1, sin theta1, cos theta2, sin theta2, dtheta1, dtheta2."""
        return jnp.stack([jnp.cos(state.theta1), jnp.sin(state.theta1), jnp.cos(state.theta2),
                          jnp.sin(state.theta2), state.dtheta1, state.dtheta2]).astype(jnp.float32)
