"""A native JAX env of your own: a slippery corridor, registered with qlearn when imported.

The agent starts in cell 0 of `length` cells; action 1 steps right, action 0 steps left, but with
probability `slip` the step goes the other way. Reaching the last cell ends the episode with +1.
"""

import jax.numpy as jnp
from flax import struct

from qlearn.envs import EnvSpec, NativeEnv, register
from qlearn.envs.core import time_limit


@struct.dataclass
class CorridorParams:
    slip: float            # probability that a step goes the other way
    max_steps: jnp.ndarray  # int32 time limit (NativeEnv truncates with it)


@struct.dataclass
class CorridorState:
    cell: jnp.ndarray  # int32, 0 .. length-1
    time: jnp.ndarray  # int32, steps in this episode (NativeEnv counts it)


class Corridor(NativeEnv):
    noise_size = 1  # one uniform per step: does this step slip?

    def __init__(self, length: int = 8, slip: float = 0.1, max_episode_steps: int | None = 100):
        self.length, self.slip, self.max_episode_steps = length, slip, max_episode_steps
        self.spec = EnvSpec("Corridor-v0", n_actions=2, n_states=length, max_steps=max_episode_steps,
                            reward_threshold=None)

    @property
    def default_params(self):
        return CorridorParams(slip=self.slip, max_steps=time_limit(self.max_episode_steps))

    def reset_env(self, noise, params):
        return CorridorState(cell=jnp.int32(0), time=jnp.int32(0))

    def step_env(self, noise, state, action, params):
        direction = jnp.where(action == 1, 1, -1) * jnp.where(noise[0] < params.slip, -1, 1)
        cell = jnp.clip(state.cell + direction, 0, self.length - 1).astype(jnp.int32)
        at_end = cell == self.length - 1
        return state.replace(cell=cell), jnp.where(at_end, 1.0, 0.0), at_end, at_end

    def observe(self, state):
        return state.cell


register("Corridor-v0", Corridor, max_episode_steps=100)
