"""Convolutional Q-networks for image observations, the DQN's choice by the observation's shape.

`MinAtarCNN` is MinAtar's own Q-network (Young & Tian 2019, examples/dqn.py): one 3x3
convolution of 16 filters, stride 1, no padding, ReLU, then Dense 128, ReLU, and one output per
action. It is the network a DQN builds for a small image (a side under `NATURE_CNN_MIN_SIDE`,
MinAtar's 10x10 grids), where the Nature DQN's 8x8 stride-4 convolutions do not fit.

`NatureCNN` is the network of Mnih et al. 2015 ("Human-level control through deep reinforcement
learning", Nature 518): three convolutions (32 8x8 stride 4, 64 4x4 stride 2, 64 3x3 stride 1,
ReLU, no padding), a 512-unit dense layer and one output per action, on a stack of 84x84 uint8
frames scaled to [0, 1] (the Atari preprocessing's). Both take the same `init` / `apply` as the
MLPs of `qlearn.agents.networks`.
"""

from __future__ import annotations

import math
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from qlearn.errors import QlearnError

MINATAR_CNN_KIND = "minatar-cnn"
# The smallest side the Nature DQN's convolutions (8x8 stride 4, 4x4 stride 2, 3x3 stride 1) take.
NATURE_CNN_MIN_SIDE = 36


class MinAtarCNN(nn.Module):
    """[B, H, W, C] float32 -> [B, n_actions] Q-values: conv 3x3 x `filters` (ReLU), then the
    Dense layers `hidden` (ReLU), then one Dense output per action.

    Attributes:
        n_actions: outputs. filters: the convolution's filters (16 in MinAtar's DQN).
        hidden: units of the Dense layers after it ((128,) in MinAtar's DQN).
    """

    n_actions: int
    filters: int = 16
    hidden: Sequence[int] = (128,)

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = nn.relu(nn.Conv(self.filters, (3, 3), strides=(1, 1), padding="VALID")(obs))
        x = x.reshape(x.shape[0], -1)
        for units in self.hidden:
            x = nn.relu(nn.Dense(units)(x))
        return nn.Dense(self.n_actions)(x)


def is_small_image(obs_shape: Sequence[int]) -> bool:
    """Whether observations of `obs_shape` are [H, W, C] images too small for the Nature DQN's CNN
    (MinAtar's [10, 10, C]), at least 3x3 for MinAtarCNN's convolution."""
    return len(obs_shape) == 3 and 3 <= min(obs_shape[:2]) < NATURE_CNN_MIN_SIDE


def minatar_cnn_for(config, n_actions: int) -> MinAtarCNN:
    """The MinAtarCNN a `DQNConfig` describes: its `hidden` layers after the convolution; a head
    the network does not have (dueling, distributional, linear) is refused in one sentence."""
    unsupported = [name for name, on in (("--dueling", config.dueling), ("--linear", config.linear),
                                         ("--distributional", config.distributional is not None)) if on]
    if unsupported:
        raise QlearnError(f"{' and '.join(unsupported)} cannot go with image observations: their convolutional "
                          "Q-network (MinAtarCNN) has a plain head; leave them out.")
    if not config.hidden or any(int(units) < 1 for units in config.hidden):
        raise QlearnError(f"hidden layers need at least 1 unit each, got {list(config.hidden)}; e.g. --hidden 128.")
    return MinAtarCNN(n_actions=n_actions, hidden=tuple(int(units) for units in config.hidden))


def describe_minatar_cnn(network: MinAtarCNN) -> dict:
    """network.json's description of `network` (what `build_minatar_cnn` rebuilds)."""
    return {"kind": MINATAR_CNN_KIND, "n_actions": network.n_actions, "filters": network.filters,
            "hidden": list(network.hidden)}


def build_minatar_cnn(described: dict) -> MinAtarCNN:
    """The MinAtarCNN a `describe_minatar_cnn` dict describes."""
    return MinAtarCNN(n_actions=described["n_actions"], filters=described["filters"],
                      hidden=tuple(described["hidden"]))


def minatar_cnn_parameters(described: dict, obs_shape: Sequence[int]) -> float:
    """Parameters of the described MinAtarCNN on [H, W, C] observations."""
    height, width, channels = obs_shape
    filters = described["filters"]
    widths = [(height - 2) * (width - 2) * filters, *described["hidden"], described["n_actions"]]
    dense = sum(float(a) * b + b for a, b in zip(widths[:-1], widths[1:]))
    return 9.0 * channels * filters + filters + dense


def minatar_cnn_activations(described: dict, obs_shape: Sequence[int]) -> int:
    """Activations of one observation through the described MinAtarCNN (the conv map and the hidden layers)."""
    height, width, _ = obs_shape
    return (height - 2) * (width - 2) * described["filters"] + sum(described["hidden"]) + math.prod(obs_shape)


# -- Atari: the Nature DQN ------------------------------------------------------------------------
NATURE_CNN_KIND = "nature-cnn"
# What the Atari preprocessing hands the agent: 84x84 gray frames, the newest 4 stacked last.
ATARI_OBS_SHAPE = (84, 84, 4)
# (features, kernel, stride) of the three convolutions, and the dense layer's units (the paper's).
NATURE_CONVOLUTIONS = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
NATURE_DENSE = 512


class NatureCNN(nn.Module):
    """The Nature DQN's Q-network.

    Attributes:
        n_actions: outputs, one Q-value per action.
        dueling: a value and an advantage head on the 512 units, Q = V + A - mean_a A.

    `__call__(obs)`: obs [B, 84, 84, 4] (uint8 pixels, or the float32 of them) -> [B, n_actions]
    float32; pixels are divided by 255 here, so the replay keeps uint8.
    """

    n_actions: int
    dueling: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs.astype(jnp.float32) / 255.0
        for features, kernel, stride in NATURE_CONVOLUTIONS:
            x = nn.relu(nn.Conv(features, (kernel, kernel), strides=(stride, stride), padding="VALID")(x))
        x = nn.relu(nn.Dense(NATURE_DENSE)(x.reshape(x.shape[0], -1)))
        if not self.dueling:
            return nn.Dense(self.n_actions)(x)
        value = nn.Dense(1, name="value")(x)
        advantage = nn.Dense(self.n_actions, name="advantage")(x)
        return value + advantage - advantage.mean(axis=-1, keepdims=True)


def describe_nature_cnn(network: NatureCNN) -> dict:
    """network.json's description of `network` (what `build_nature_cnn` rebuilds)."""
    return {"kind": NATURE_CNN_KIND, "n_actions": network.n_actions, "hidden": [], "dueling": network.dueling}


def build_nature_cnn(described: dict) -> NatureCNN:
    """The NatureCNN a `describe_nature_cnn` dict describes."""
    return NatureCNN(n_actions=described["n_actions"], dueling=described.get("dueling", False))


def is_stacked_frames(obs_shape) -> bool:
    """Whether an observation of this shape is the Atari preprocessing's stack of frames."""
    return tuple(obs_shape or ()) == ATARI_OBS_SHAPE


def conv_output_size(height: int, kernel: int, stride: int) -> int:
    """Side of a VALID convolution's output: (84, 8, 4) -> 20."""
    return (height - kernel) // stride + 1


def nature_cnn_parameters(n_actions: int, obs_shape=ATARI_OBS_SHAPE, dueling: bool = False) -> float:
    """Weights and biases of a `NatureCNN` on `obs_shape` [H, W, C]: 1,686,180 for 4 actions."""
    side, channels, total = obs_shape[0], obs_shape[-1], 0.0
    for features, kernel, stride in NATURE_CONVOLUTIONS:
        total += kernel * kernel * channels * features + features
        side, channels = conv_output_size(side, kernel, stride), features
    total += side * side * channels * NATURE_DENSE + NATURE_DENSE
    heads = [1, n_actions] if dueling else [n_actions]
    return total + sum(NATURE_DENSE * out + out for out in heads)


def nature_cnn_activations(obs_shape=ATARI_OBS_SHAPE) -> int:
    """Activations of one observation through the network (floats): the scaled input, each
    convolution's output and the dense layer's units."""
    side, count = obs_shape[0], obs_shape[0] * obs_shape[1] * obs_shape[-1]
    for features, kernel, stride in NATURE_CONVOLUTIONS:
        side = conv_output_size(side, kernel, stride)
        count += side * side * features
    return count + NATURE_DENSE
