"""Shared helpers for the classic-control parity tests: Gymnasium's own classes are the truth."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.envs.acrobot import AcrobotState
from qlearn.envs.cartpole import CartPoleState
from qlearn.envs.mountain_car import MountainCarState
from qlearn.envs.pendulum import PendulumState

STATE_CLASSES = {
    "CartPole-v1": CartPoleState,
    "MountainCar-v0": MountainCarState,
    "Acrobot-v1": AcrobotState,
    "Pendulum-v1": PendulumState,
}
IDS = tuple(STATE_CLASSES)


def native_state(env_id: str, values, time: int = 0):
    """The native state of a Gymnasium `env.unwrapped.state`, in JAX's default float dtype (not
    weakly typed: a weak float64 would turn float32 when it meets Pendulum's float32 torque)."""
    dtype = jnp.result_type(float)
    fields = [jnp.asarray(v, dtype) for v in np.asarray(values, np.float64)]
    return STATE_CLASSES[env_id](*fields, time=jnp.int32(time))


def stack_states(states):
    """One batched state from a list of states."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *states)


def random_states(env_id: str, rng: np.random.Generator, n: int, fast: bool = False) -> np.ndarray:
    """[n, d] float64 states over the state space, a third of them near a termination bound.

    Acrobot's velocities stay within half their bounds unless `fast`: near the bounds one RK4
    step spans several radians and float32 rounding grows to ~3e-4 (see the fast-state test).
    """
    near = rng.random(n) < 1 / 3
    sign = rng.choice([-1.0, 1.0], n)
    edge = rng.uniform(-0.02, 0.02, n)
    if env_id == "CartPole-v1":
        theta_bound = 12 * 2 * math.pi / 360
        states = np.stack([rng.uniform(-2.4, 2.4, n), rng.uniform(-3, 3, n),
                           rng.uniform(-theta_bound, theta_bound, n), rng.uniform(-3, 3, n)], 1)
        states[near, 0] = sign[near] * (2.4 + edge[near])
        tilted = near & (rng.random(n) < 0.5)
        states[tilted, 2] = sign[tilted] * theta_bound + edge[tilted] / 10
        return states
    if env_id == "MountainCar-v0":
        states = np.stack([rng.uniform(-1.2, 0.6, n), rng.uniform(-0.07, 0.07, n)], 1)
        wall = near & (rng.random(n) < 0.5)
        states[near, 0] = 0.5 + edge[near] / 2  # the flag
        states[wall, 0] = -1.2 + np.abs(edge[wall])  # the left wall
        states[wall, 1] = -np.abs(states[wall, 1])
        return states
    if env_id == "Acrobot-v1":
        scale = 1.0 if fast else 0.5
        states = np.stack([rng.uniform(-math.pi, math.pi, n), rng.uniform(-math.pi, math.pi, n),
                           rng.uniform(-4 * math.pi, 4 * math.pi, n) * scale,
                           rng.uniform(-9 * math.pi, 9 * math.pi, n) * scale], 1)
        # Near the goal line: link 1 up, link 2 level with it; slow, so one step lands close to it.
        states[near, 0] = math.pi + edge[near]
        states[near, 1] = sign[near] * math.pi / 2 + edge[near]
        states[near, 2:] = rng.uniform(-0.05, 0.05, (int(near.sum()), 2))
        return states
    # Pendulum: angles of several turns (Gymnasium does not wrap th), velocities up to the limit.
    return np.stack([rng.uniform(-3 * math.pi, 3 * math.pi, n), rng.uniform(-8, 8, n)], 1)


def termination_margin(env_id: str, gym_unwrapped) -> float:
    """How far Gymnasium's state is from flipping `terminated` (where float32 may round it over)."""
    s = np.asarray(gym_unwrapped.state, np.float64)
    if env_id == "CartPole-v1":
        return min(abs(abs(s[0]) - gym_unwrapped.x_threshold), abs(abs(s[2]) - gym_unwrapped.theta_threshold_radians))
    if env_id == "MountainCar-v0":
        return min(abs(s[0] - gym_unwrapped.goal_position), abs(s[1] - gym_unwrapped.goal_velocity))
    if env_id == "Acrobot-v1":
        return abs(-math.cos(s[0]) - math.cos(s[1] + s[0]) - 1.0)
    return math.inf


def random_action(env, rng: np.random.Generator):
    """A uniform action: an index, or Pendulum's torque [1] (beyond the bounds, to test the clip)."""
    if env.spec.n_actions:
        return int(rng.integers(env.spec.n_actions))
    return rng.uniform(-3.0, 3.0, (1,)).astype(np.float32)


def balancing_action(obs: np.ndarray, rng: np.random.Generator) -> int:
    """CartPole: a noisy push toward keeping the pole up (long episodes that reach the limit)."""
    x, x_dot, theta, theta_dot = obs
    push = theta + 0.5 * theta_dot + 0.01 * x + 0.1 * x_dot
    return int(push > 0) if rng.random() < 0.9 else int(rng.integers(2))
