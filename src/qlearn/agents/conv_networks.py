"""Convolutional Q-networks for [H, W, C] observations.

`MinAtarCNN` is MinAtar's own Q-network (Young & Tian 2019, examples/dqn.py): one 3x3
convolution of 16 filters, stride 1, no padding, ReLU, then Dense 128, ReLU, and one output per
action. It is the network a DQN builds for a small image (a side under `NATURE_CNN_MIN_SIDE`,
MinAtar's 10x10 grids), where the Nature DQN's 8x8 stride-4 convolutions do not fit.
"""

from __future__ import annotations

import math
from typing import Sequence

import flax.linen as nn
import jax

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
