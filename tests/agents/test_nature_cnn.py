"""The Nature DQN's network, how the DQN picks it, how a run describes it, what it costs in memory."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qlearn.agents.conv_networks import MinAtarCNN, NatureCNN, nature_cnn_parameters
from qlearn.agents.dqn import DQNAgent
from qlearn.agents.dqn_config import DQNConfig
from qlearn.agents.memory import check_dqn_memory, dqn_lane_bytes
from qlearn.agents.networks import MLP, network_config
from qlearn.envs.core import EnvSpec
from qlearn.errors import QlearnError
from qlearn.training.agent_files import saved_network

ATARI = EnvSpec(id="ALE/Breakout-v5", n_actions=4, n_states=None, obs_shape=(84, 84, 4), max_steps=None,
                reward_threshold=None)


def parameter_count(params) -> int:
    return sum(leaf.size for leaf in jax.tree.leaves(params))


def test_the_nature_cnn_has_the_papers_layers():
    network = NatureCNN(n_actions=4)
    params = network.init(jax.random.key(0), jnp.zeros((1, 84, 84, 4), jnp.uint8))
    shapes = {name: layer["kernel"].shape for name, layer in params["params"].items()}
    assert shapes == {"Conv_0": (8, 8, 4, 32), "Conv_1": (4, 4, 32, 64), "Conv_2": (3, 3, 64, 64),
                      "Dense_0": (7 * 7 * 64, 512), "Dense_1": (512, 4)}
    # By hand: 8224 + 32832 + 36928 conv, 1,606,144 dense, 2052 head.
    assert parameter_count(params) == 1_686_180 == nature_cnn_parameters(4)
    dueling = NatureCNN(n_actions=6, dueling=True)
    assert parameter_count(dueling.init(jax.random.key(0), jnp.zeros((1, 84, 84, 4)))) == \
        nature_cnn_parameters(6, dueling=True)


def test_pixels_are_scaled_to_one():
    network = NatureCNN(n_actions=3)
    pixels = jax.random.randint(jax.random.key(1), (2, 84, 84, 4), 0, 256).astype(jnp.uint8)
    params = network.init(jax.random.key(0), pixels)
    q = network.apply(params, pixels)
    assert q.shape == (2, 3) and q.dtype == jnp.float32
    np.testing.assert_allclose(q, network.apply(params, pixels.astype(jnp.float32)), rtol=1e-6)
    # The first convolution sees pixels / 255: its pre-activations are W * x / 255 + b.
    conv = params["params"]["Conv_0"]
    first = jax.lax.conv_general_dilated(pixels.astype(jnp.float32) / 255.0, conv["kernel"], (4, 4), "VALID",
                                         dimension_numbers=("NHWC", "HWIO", "NHWC")) + conv["bias"]
    assert first.shape == (2, 20, 20, 32)
    assert float(jnp.abs(first).max()) < 10  # raw 0..255 pixels would give hundreds


def test_the_dqn_picks_the_nature_cnn_for_stacked_frames_only():
    assert isinstance(DQNAgent(DQNConfig(buffer_size=1000), ATARI).network, NatureCNN)
    vector = dataclasses.replace(ATARI, obs_shape=(8,))
    assert isinstance(DQNAgent(DQNConfig(buffer_size=1000), vector).network, MLP)
    minatar_like = dataclasses.replace(ATARI, obs_shape=(10, 10, 4))  # not 84x84 frames: MinAtar's network
    assert isinstance(DQNAgent(DQNConfig(buffer_size=1000), minatar_like).network, MinAtarCNN)


def test_stacked_frames_refuse_what_the_frame_replay_does_not_do():
    for options in ({"prioritized": True}, {"n_step": 3}):
        with pytest.raises(QlearnError, match="single frames"):
            DQNAgent(DQNConfig(buffer_size=1000, **options), ATARI)
    with pytest.raises(QlearnError, match="convolutional"):
        DQNAgent(DQNConfig(buffer_size=1000, distributional="c51"), ATARI)


def test_a_saved_run_rebuilds_the_network(tmp_path):
    import json

    network = DQNAgent(DQNConfig(buffer_size=1000, dueling=True), ATARI).network
    described = network_config(network)
    assert described == {"kind": "nature-cnn", "n_actions": 4, "hidden": [], "dueling": True}
    (tmp_path / "network.json").write_text(json.dumps({"network": described}))
    assert saved_network(tmp_path, ATARI) == network


def test_the_memory_estimate_is_one_uint8_frame_a_transition(monkeypatch):
    config = DQNConfig(buffer_size=1_000_000)
    buffer, weights = dqn_lane_bytes(config, ATARI, NatureCNN(n_actions=4))
    # 84 * 84 pixels, an int32 action, a float32 reward and two flags a row.
    assert buffer == 1_000_000 * (84 * 84 + 4 + 4 + 2)
    assert weights > nature_cnn_parameters(4) * 4 * 5  # online, target, gradient, Adam's two moments
    monkeypatch.setenv("QLEARN_MAX_MEMORY", "4G")
    with pytest.raises(QlearnError, match=r"1,000,000 uint8 frames, stacks rebuilt when sampled \(6.58 GiB\)"):
        check_dqn_memory(config, ATARI, NatureCNN(n_actions=4))
    monkeypatch.setenv("QLEARN_MAX_MEMORY", "8G")
    check_dqn_memory(config, ATARI, NatureCNN(n_actions=4))  # as float32 stacks: 210 GiB


def test_the_replay_keeps_uint8_frames_and_learns_from_them():
    agent = DQNAgent(DQNConfig(buffer_size=64, batch_size=4, learning_starts=0), ATARI)
    state = agent.init(jax.random.key(0))
    assert state.buffer.frames.shape == (64, 1, 84, 84) and state.buffer.frames.dtype == jnp.uint8
    assert state.recent.obs.dtype == jnp.uint8
