"""Q-networks: Flax modules that map a batch of observations to one value per action.

A network is anything with Flax's two methods,

    params = network.init(key, obs)        # obs: [B, *obs_shape] float32
    q = network.apply(params, obs)         # q: [B, n_actions] float32

so any `flax.linen.Module` of that shape can replace the built-in ones, and `KerasQNetwork`
(`qlearn.agents.keras_network`, the `qlearn[keras]` extra) wraps a Keras 3 model the same way. Discrete observations (a tabular env's state index) arrive one-hot
encoded (`encode_observations`), which makes a bias-free `Linear` layer exactly the book's chapter 5
Q-network: one weight per (state, action), a Q-table learned by gradient descent.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from qlearn.agents.keras_network import KerasQNetwork  # noqa: F401  (keras itself loads only when used)
from qlearn.errors import QlearnError


class MLP(nn.Module):
    """A multilayer perceptron Q-network, optionally with a dueling head (Wang et al. 2016).

    Attributes:
        n_actions: outputs, one Q-value per action.
        hidden: units of each hidden layer (ReLU).
        dueling: split the last layer into a state value V(s) and advantages A(s, a), combined as
            Q = V + A - mean_a A (the mean keeps V and A identifiable).
    """

    n_actions: int
    hidden: Sequence[int] = (64, 64)
    dueling: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs.reshape(obs.shape[0], -1)
        for units in self.hidden:
            x = nn.relu(nn.Dense(units)(x))
        if not self.dueling:
            return nn.Dense(self.n_actions)(x)
        value = nn.Dense(1, name="value")(x)
        advantage = nn.Dense(self.n_actions, name="advantage")(x)
        return value + advantage - advantage.mean(axis=-1, keepdims=True)


class Linear(nn.Module):
    """One bias-free linear layer starting at zero: on one-hot states, a Q-table (the book's ch. 5)."""

    n_actions: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs.reshape(obs.shape[0], -1)
        return nn.Dense(self.n_actions, use_bias=False, kernel_init=nn.initializers.zeros)(x)


def encode_observations(obs: jax.Array, n_states: int | None) -> jax.Array:
    """[B, ...] network input: one-hot [B, n_states] for discrete states, else float32 as given."""
    if n_states is not None:
        return jax.nn.one_hot(obs, n_states, dtype=jnp.float32)
    return obs.astype(jnp.float32)


def build_network(n_actions: int, hidden: Sequence[int], dueling: bool = False, linear: bool = False):
    """The built-in network of a config: `Linear` or an `MLP`, with its sizes checked."""
    if linear:
        return Linear(n_actions=n_actions)
    if not hidden or any(int(units) < 1 for units in hidden):
        raise QlearnError(f"hidden layers need at least 1 unit each, got {list(hidden)}; e.g. --hidden 64,64.")
    return MLP(n_actions=n_actions, hidden=tuple(int(units) for units in hidden), dueling=dueling)


def network_config(network) -> dict | None:
    """What rebuilds a built-in network (saved beside its parameters); None for a user's own."""
    if isinstance(network, MLP):
        return {"kind": "mlp", "n_actions": network.n_actions, "hidden": list(network.hidden),
                "dueling": network.dueling}
    if isinstance(network, Linear):
        return {"kind": "linear", "n_actions": network.n_actions}
    return None
