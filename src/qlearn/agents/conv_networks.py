"""Convolutional Q-networks for image observations.

`NatureCNN` is the network of Mnih et al. 2015 ("Human-level control through deep reinforcement
learning", Nature 518): three convolutions (32 8x8 stride 4, 64 4x4 stride 2, 64 3x3 stride 1,
ReLU, no padding), a 512-unit dense layer and one output per action, on a stack of 84x84 uint8
frames scaled to [0, 1]. It takes the same `init` / `apply` as the MLPs of `qlearn.agents.networks`.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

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
