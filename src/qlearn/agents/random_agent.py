"""The random baseline: every action uniformly at random, learning nothing."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.agents.base import Transition


@struct.dataclass
class RandomState:
    """Only counters: a random agent has nothing to learn.

    Attributes:
        n_actions: the size of the action space, a static int (read off the spec), so that
            `policy_probs` can shape its [S, A] array inside a compiled program.
        step: int32 transitions seen; episode: int32 episodes finished.
    """

    step: jax.Array
    episode: jax.Array
    n_actions: int = struct.field(pytree_node=False, default=1)


@dataclasses.dataclass(frozen=True)
class RandomAgent:
    """Uniformly random actions: the baseline every result is shown beside."""

    rule: str = "random"
    name: str = "random"
    needs_next_action: bool = False
    noise_size: int = 1

    def init(self, key: jax.Array, spec) -> RandomState:
        del key
        return RandomState(step=jnp.int32(0), episode=jnp.int32(0), n_actions=int(spec.n_actions))

    def act(self, state: RandomState, obs, u, explore: bool = True):
        """A uniformly random action, whatever `explore` says."""
        del obs, explore
        return jnp.minimum(jnp.floor(u * state.n_actions), state.n_actions - 1).astype(jnp.int32)

    def learn(self, state: RandomState, t: Transition, u=0.0) -> RandomState:
        done = (t.terminated | t.truncated).astype(jnp.int32)
        live = (t.mask > 0).astype(jnp.int32)
        return state.replace(step=state.step + live, episode=state.episode + live * done)

    def policy_probs(self, state: RandomState, n_states: int, explore: bool = False):
        """[S, A] the uniform policy."""
        del explore
        return jnp.full((n_states, state.n_actions), 1.0 / state.n_actions)


@dataclasses.dataclass(frozen=True)
class BoxRandomAgent(RandomAgent):
    """Uniformly random actions in a Box: each dimension uniform in [low, high] (the baseline of
    TD3 and SAC). `act` takes one uniform per action dimension (`act_noise_shape`)."""

    low: tuple[float, ...] = (0.0,)
    high: tuple[float, ...] = (1.0,)

    def __post_init__(self):
        object.__setattr__(self, "noise_size", len(self.low))

    @property
    def act_noise_shape(self) -> tuple[int, ...]:
        return (len(self.low),)

    def init(self, key: jax.Array, spec) -> RandomState:
        del key, spec
        return RandomState(step=jnp.int32(0), episode=jnp.int32(0), n_actions=1)

    def act(self, state: RandomState, obs, u, explore: bool = True):
        """[A] float32: low + u * (high - low), u [A] uniforms."""
        del state, obs, explore
        low, high = jnp.asarray(self.low, jnp.float32), jnp.asarray(self.high, jnp.float32)
        return low + jnp.broadcast_to(jnp.asarray(u, jnp.float32), low.shape) * (high - low)


def random_agent_for(spec) -> RandomAgent:
    """The random baseline of `spec`'s actions: a uniform index of Discrete actions, or a uniform
    point of a Box (flattened to its `action_shape`'s size)."""
    if spec.n_actions is None and spec.action_shape:
        import math

        size = math.prod(spec.action_shape)
        return BoxRandomAgent(low=tuple(float(x) for x in spec.action_low)[:size],
                              high=tuple(float(x) for x in spec.action_high)[:size])
    return RandomAgent()
