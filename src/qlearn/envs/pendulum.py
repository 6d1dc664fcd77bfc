"""Pendulum: Gymnasium's Pendulum-v1 (swing a pendulum up and hold it) as a functional JAX env.

State `(th [rad], thdot [rad/s])`, th = 0 upright; the action is a torque in [-2, 2] N m, shape
(1,) as Gymnasium's Box (use `wrappers.discrete_actions` for Q-learning). Reward
`-(angle_normalize(th)**2 + 0.1 * thdot**2 + 0.001 * u**2)`, computed on the state before the
step; episodes never terminate, only the time limit ends them. Observation (cos th, sin th, thdot).

Noise of one step (`noise_size`): the 2 uniforms of the start state on auto-reset.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.envs._checks import check_max_steps, check_real
from qlearn.envs.core import EnvSpec, NativeEnv, time_limit, uniform_between

MAX_SPEED, MAX_TORQUE = 8.0, 2.0


@struct.dataclass
class PendulumState:
    """Angle th [rad] (not wrapped) and angular velocity thdot [rad/s]; time: int32 steps."""

    th: jax.Array
    thdot: jax.Array
    time: jax.Array


@struct.dataclass
class PendulumParams:
    """Physics constants (float scalars, SI units) and the int32 time limit `max_steps`."""

    max_speed: jax.Array
    max_torque: jax.Array
    dt: jax.Array
    g: jax.Array
    m: jax.Array
    l: jax.Array  # noqa: E741 (Gymnasium's name for the length)
    max_steps: jax.Array


def angle_normalize(x: jax.Array) -> jax.Array:
    """`x` [rad] wrapped into [-pi, pi)."""
    return ((x + math.pi) % (2 * math.pi)) - math.pi


class Pendulum(NativeEnv):
    """Gymnasium's Pendulum-v1 with its gravity `g` and a time limit; continuous actions."""

    noise_size = 2

    def __init__(self, g: float = 10.0, max_episode_steps: int | None = 200):
        self.g = check_real("g", g, "9.81")
        max_steps = check_max_steps(max_episode_steps)
        kwargs = {"g": self.g} if self.g != 10.0 else {}
        if max_steps != 200:
            kwargs["max_episode_steps"] = max_steps
        self.spec = EnvSpec("Pendulum-v1", None, obs_shape=(3,), max_steps=max_steps, reward_threshold=None,
                            kwargs=kwargs, obs_low=(-1.0, -1.0, -MAX_SPEED), obs_high=(1.0, 1.0, MAX_SPEED),
                            action_shape=(1,), action_low=(-MAX_TORQUE,), action_high=(MAX_TORQUE,))

    @property
    def default_params(self) -> PendulumParams:
        """Gymnasium's constants, `g` and `spec.max_steps`."""
        return PendulumParams(
            max_speed=jnp.asarray(MAX_SPEED), max_torque=jnp.asarray(MAX_TORQUE), dt=jnp.asarray(0.05),
            g=jnp.asarray(self.g), m=jnp.asarray(1.0), l=jnp.asarray(1.0), max_steps=time_limit(self.spec.max_steps),
        )

    def reset_env(self, noise: jax.Array, params: PendulumParams) -> PendulumState:
        """th uniform in [-pi, pi] from `noise[0]`, thdot uniform in [-1, 1] from `noise[1]`."""
        th = uniform_between(noise[0], -math.pi, math.pi)
        thdot = uniform_between(noise[1], -1.0, 1.0)
        return PendulumState(th=th, thdot=thdot, time=jnp.int32(0))

    def step_env(self, noise: jax.Array, state: PendulumState, action, params: PendulumParams):
        """Torque `action` [1] (clipped to max_torque), one Euler step: `(state, r, term, success)`."""
        p = params
        u = jnp.clip(jnp.reshape(action, (-1,))[0], -p.max_torque, p.max_torque)
        costs = angle_normalize(state.th) ** 2 + 0.1 * state.thdot**2 + 0.001 * u**2
        thdot = state.thdot + (3 * p.g / (2 * p.l) * jnp.sin(state.th) + 3.0 / (p.m * p.l**2) * u) * p.dt
        thdot = jnp.clip(thdot, -p.max_speed, p.max_speed)
        moved = state.replace(th=state.th + thdot * p.dt, thdot=thdot)
        never = jnp.bool_(False)
        return moved, (-costs).astype(jnp.float32), never, never

    def observe(self, state: PendulumState) -> jax.Array:
        """float32 [3]: cos th, sin th, thdot."""
        return jnp.stack([jnp.cos(state.th), jnp.sin(state.th), state.thdot]).astype(jnp.float32)
