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

from qlearn.agents.conv_networks import (
    MinAtarCNN, NatureCNN, describe_minatar_cnn, describe_nature_cnn, is_small_image, is_stacked_frames,
    minatar_cnn_for)
from qlearn.agents.distributional import expected_values
from qlearn.agents.keras_network import KerasQNetwork  # noqa: F401  (keras itself loads only when used)
from qlearn.errors import QlearnError


class MLP(nn.Module):
    """A multilayer perceptron Q-network, optionally with a dueling head (Wang et al. 2016).

    Attributes:
        n_actions: outputs, one Q-value per action.
        hidden: units of each hidden layer (ReLU).
        dueling: split the last layer into a state value V(s) and advantages A(s, a), combined as
            Q = V + A - mean_a A (the mean keeps V and A identifiable).
        layer_norm: LayerNorm between each hidden Dense layer and its ReLU (PQN's network).
    """

    n_actions: int
    hidden: Sequence[int] = (64, 64)
    dueling: bool = False
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = torso(obs, self.hidden, self.layer_norm)
        if not self.dueling:
            return nn.Dense(self.n_actions)(x)
        value = nn.Dense(1, name="value")(x)
        advantage = nn.Dense(self.n_actions, name="advantage")(x)
        return value + advantage - advantage.mean(axis=-1, keepdims=True)


def torso(obs: jax.Array, hidden: Sequence[int], layer_norm: bool = False) -> jax.Array:
    """[B, hidden[-1]] the hidden layers of an MLP on [B, ...] observations (inside a compact module)."""
    x = obs.reshape(obs.shape[0], -1)
    for units in hidden:
        x = nn.Dense(units)(x)
        x = nn.relu(nn.LayerNorm()(x) if layer_norm else x)
    return x


class DistributionalMLP(nn.Module):
    """An MLP whose head gives a return distribution per action: C51's categorical logits on fixed
    atoms (Bellemare et al. 2017) or QR-DQN's quantiles (Dabney et al. 2018).

    `apply(params, obs)` is the Q-values [B, A], the distribution's mean, so acting, evaluation and
    saved runs treat it as any Q-network; `apply(params, obs, method="distribution")` is the
    [B, A, atoms] head the losses read (`qlearn.agents.distributional`).

    Attributes:
        n_actions: actions. hidden: units of each hidden layer (ReLU).
        kind: "c51" (logits over `atoms` fixed atoms on [v_min, v_max]) or "qr" (`atoms` quantiles).
        dueling: a value and an advantage stream per atom, V + A - mean_a A, before C51's softmax
            (Rainbow's dueling on distributions, Hessel et al. 2018).
        atoms: atoms (C51) or quantiles (QR). v_min, v_max: C51's support (QR ignores them).
    """

    n_actions: int
    hidden: Sequence[int] = (64, 64)
    kind: str = "c51"
    dueling: bool = False
    atoms: int = 51
    v_min: float = -10.0
    v_max: float = 10.0

    @property
    def support(self) -> jax.Array:
        """[atoms] C51's fixed atoms z_i, evenly spaced on [v_min, v_max]."""
        return jnp.linspace(self.v_min, self.v_max, self.atoms, dtype=jnp.float32)

    @nn.compact
    def distribution(self, obs: jax.Array) -> jax.Array:
        """[B, A, atoms]: C51's logits, or QR's quantile values."""
        x = torso(obs, self.hidden)
        out = nn.Dense(self.n_actions * self.atoms)(x).reshape(-1, self.n_actions, self.atoms)
        if not self.dueling:
            return out
        value = nn.Dense(self.atoms, name="value")(x)[:, None, :]
        return value + out - out.mean(axis=1, keepdims=True)

    def __call__(self, obs: jax.Array) -> jax.Array:
        return expected_values(self.distribution(obs), self.kind, self.support)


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


def build_network(n_actions: int, hidden: Sequence[int], dueling: bool = False, linear: bool = False,
                  layer_norm: bool = False, distributional: dict | None = None):
    """The built-in network of a config: `Linear`, an `MLP`, or a distributional MLP
    (`distributional`: {"kind": "c51" or "qr", "atoms", "v_min", "v_max"}), with its sizes checked
    (the convolutional ones: `qlearn.agents.conv_networks`)."""
    if linear:
        return Linear(n_actions=n_actions)
    if not hidden or any(int(units) < 1 for units in hidden):
        raise QlearnError(f"hidden layers need at least 1 unit each, got {list(hidden)}; e.g. --hidden 64,64.")
    hidden = tuple(int(units) for units in hidden)
    if distributional is not None:
        return DistributionalMLP(n_actions=n_actions, hidden=hidden, dueling=dueling, **distributional)
    return MLP(n_actions=n_actions, hidden=hidden, dueling=dueling, layer_norm=layer_norm)


def config_network(config, n_actions: int, obs_shape: Sequence[int] = ()):
    """The built-in network a `DQNConfig` (or `PQNConfig`) describes for observations of `obs_shape`."""
    if is_small_image(obs_shape):  # conv branch: MinAtar's [10, 10, C] grids
        return minatar_cnn_for(config, n_actions)
    # conv: stacked 84x84 frames (the Atari preprocessing's) get the Nature DQN's network.
    if is_stacked_frames(obs_shape) and not config.linear:
        if config.distributional is not None:
            raise QlearnError(f"--distributional {config.distributional} has no convolutional network for image "
                              "observations yet; leave --distributional out for the Nature DQN's network.")
        return NatureCNN(n_actions=n_actions, dueling=config.dueling)
    distributional = None
    if config.distributional is not None:
        distributional = {"kind": config.distributional, "atoms": config.atoms, "v_min": config.v_min,
                          "v_max": config.v_max}
    return build_network(n_actions, config.hidden, config.dueling, config.linear,
                         layer_norm=getattr(config, "layer_norm", False), distributional=distributional)


def network_config(network) -> dict | None:
    """What rebuilds a built-in network (saved beside its parameters); None for a user's own."""
    if isinstance(network, DistributionalMLP):
        return {"kind": network.kind, "n_actions": network.n_actions, "hidden": list(network.hidden),
                "dueling": network.dueling, "atoms": network.atoms, "v_min": network.v_min, "v_max": network.v_max}
    if isinstance(network, MLP):
        described = {"kind": "mlp", "n_actions": network.n_actions, "hidden": list(network.hidden),
                     "dueling": network.dueling}
        return {**described, "layer_norm": True} if network.layer_norm else described
    if isinstance(network, Linear):
        return {"kind": "linear", "n_actions": network.n_actions}
    if isinstance(network, MinAtarCNN):  # conv branch
        return describe_minatar_cnn(network)
    if isinstance(network, NatureCNN):  # conv
        return describe_nature_cnn(network)
    return None
