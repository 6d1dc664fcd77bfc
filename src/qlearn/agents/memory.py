"""What a DQN lane would allocate, estimated from its sizes before anything is built.

A `--buffer-size 1000000000` or a network.json asking for layers of 10^8 units used to take
minutes of swapping, or abort in XLA with a C++ stack dump; `check_dqn_memory` refuses them in
one sentence within milliseconds. `DQNAgent` checks one lane when it is built; the training code
checks all its lanes (seeds x grid points) with `lanes=`.
"""

from __future__ import annotations

import math

import qlearn.limits as limits
from qlearn.agents.conv_networks import (
    MINATAR_CNN_KIND, NATURE_CNN_KIND, is_stacked_frames, minatar_cnn_activations, minatar_cnn_parameters,
    nature_cnn_activations, nature_cnn_parameters)
from qlearn.agents.networks import network_config


def network_inputs(spec) -> int:
    """Inputs of the network: one-hot width for discrete states, else the observation's size."""
    return int(spec.n_states) if spec.n_states is not None else int(math.prod(spec.obs_shape))


def network_parameters(network, n_inputs: int, obs_shape: tuple[int, ...] = ()) -> float | None:
    """Parameters of a built-in network (`MLP`, `Linear`, `MinAtarCNN` on `obs_shape`) on
    `n_inputs`; None for a user's own."""
    described = network_config(network)
    if described is None:
        return None
    if described["kind"] == MINATAR_CNN_KIND:  # conv branch
        return minatar_cnn_parameters(described, obs_shape)
    # A distributional head has one output per (action, atom).
    n_actions = described["n_actions"] * described.get("atoms", 1)
    if described["kind"] == "linear":
        return float(n_inputs) * n_actions
    if described["kind"] == NATURE_CNN_KIND:
        return nature_cnn_parameters(n_actions, dueling=described["dueling"])
    hidden = [int(units) for units in described["hidden"]]
    body = limits.dense_parameters([n_inputs, *hidden])
    last = hidden[-1] if hidden else n_inputs
    if described["dueling"]:
        value = described.get("atoms", 1)
        return body + limits.dense_parameters([last, value]) + limits.dense_parameters([last, n_actions])
    return body + limits.dense_parameters([last, n_actions])


def network_copies(config) -> float:
    """Copies of the parameters a lane holds: online, target and gradient, plus Adam's two moments."""
    return 3.0 + (2.0 if config.optimizer == "adam" else 0.0)


def activation_bytes(config, network, obs_shape: tuple[int, ...] = ()) -> float:
    """The activations of one gradient step: a batch through the hidden layers, three passes
    (online, target, double DQN's online on next states), kept for the backward pass."""
    described = network_config(network)
    widths = sum(described.get("hidden", ())) if described else 0
    if described and described["kind"] == MINATAR_CNN_KIND:  # conv branch: the feature maps too
        widths = minatar_cnn_activations(described, obs_shape)
    if described and described["kind"] == NATURE_CNN_KIND:
        widths = nature_cnn_activations()
    batch = config.learning_batch()
    return float(batch) * widths * limits.FLOAT32 * 3 * 2


def dqn_lane_bytes(config, spec, network) -> tuple[float, float]:
    """(replay buffer bytes, network bytes) of one lane."""
    n_inputs = network_inputs(spec)
    obs_size = math.prod(spec.obs_shape) if spec.obs_shape else 1
    buffer = limits.replay_buffer_bytes(config.kept_transitions(), obs_size) if config.kept_transitions() else 0.0
    if config.replay and is_stacked_frames(spec.obs_shape):  # one uint8 frame a transition
        buffer = limits.frame_replay_bytes(config.kept_transitions(), math.prod(spec.obs_shape[:-1]))
    parameters = network_parameters(network, n_inputs, spec.obs_shape) or 0.0
    weights = (limits.network_bytes(parameters, copies=network_copies(config))
               + activation_bytes(config, network, spec.obs_shape))
    return buffer, weights


def check_dqn_memory(config, spec, network, lanes: int = 1) -> None:
    """Refuse, in one sentence, a DQN whose `lanes` replay buffers and networks cannot fit."""
    buffer, weights = dqn_lane_bytes(config, spec, network)
    parameters = network_parameters(network, network_inputs(spec), spec.obs_shape)
    parts = []
    if config.replay and is_stacked_frames(spec.obs_shape):
        parts.append(f"a replay buffer of {config.buffer_size:,} uint8 frames, stacks rebuilt when sampled "
                     f"({limits.format_bytes(buffer)})")
    elif config.replay:
        parts.append(f"a replay buffer of {config.buffer_size:,} transitions ({limits.format_bytes(buffer)})")
    elif config.kept_transitions():
        parts.append(f"a rollout of {config.kept_transitions():,} transitions ({limits.format_bytes(buffer)})")
    if parameters is not None:
        parts.append(f"a network of {parameters:,.0f} parameters ({limits.format_bytes(weights)} with its copies)")
    lane_text = f"{lanes:,} lanes (seeds x grid points) of " if lanes > 1 else ""
    hint = ("give a smaller --buffer-size" if config.replay else "give fewer --num-envs or --train-frequency")
    hint += ("" if is_stacked_frames(spec.obs_shape) else " or smaller --hidden layers") + (
        ", or fewer seeds" if lanes > 1 else "")
    limits.check_fits((buffer + weights) * lanes, f"a DQN with {lane_text}{' and '.join(parts) or 'its state'}", hint)
