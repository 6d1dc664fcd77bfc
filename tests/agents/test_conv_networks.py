"""MinAtar's convolutional Q-network (MinAtarCNN): its sizes, the DQN's choice of it, and a saved run that reloads
(the Nature DQN's network: test_nature_cnn.py)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qlearn
from qlearn.agents.conv_networks import MinAtarCNN, is_small_image
from qlearn.agents.dqn import DQNAgent
from qlearn.agents.dqn_config import DQNConfig
from qlearn.agents.memory import network_parameters
from qlearn.errors import QlearnError
from qlearn.training.agent_files import saved_network
from qlearn.training.config import TrainConfig


def parameter_count(params) -> int:
    return sum(leaf.size for leaf in jax.tree.leaves(params))


def test_minatar_cnn_has_the_papers_layers():
    net = MinAtarCNN(n_actions=3)
    params = net.init(jax.random.key(0), jnp.zeros((1, 10, 10, 4)))
    kernels = {name: layer["kernel"].shape for name, layer in params["params"].items()}
    # 3x3 x 4 channels -> 16 filters, (10-2)^2 x 16 = 1024 -> 128 -> 3 actions
    assert kernels == {"Conv_0": (3, 3, 4, 16), "Dense_0": (1024, 128), "Dense_1": (128, 3)}
    # 592 + 131,200 + 387 weights and biases, counted by hand
    assert parameter_count(params) == 132_179
    assert net.apply(params, jnp.ones((5, 10, 10, 4))).shape == (5, 3)


def test_the_memory_estimate_counts_the_conv_networks_parameters():
    net = MinAtarCNN(n_actions=6, hidden=(64,))
    params = net.init(jax.random.key(0), jnp.zeros((1, 10, 10, 7)))
    assert network_parameters(net, 700, (10, 10, 7)) == parameter_count(params)


def test_dqn_builds_the_conv_network_for_a_grid_and_an_mlp_for_a_vector():
    breakout = qlearn.make("MinAtar/Breakout-v1")
    agent = DQNAgent(DQNConfig(hidden=(128,)), breakout.spec)
    assert isinstance(agent.network, MinAtarCNN) and agent.network.hidden == (128,)
    assert not isinstance(DQNAgent(DQNConfig(), qlearn.make("CartPole-v1").spec).network, MinAtarCNN)
    assert is_small_image((10, 10, 4)) and not is_small_image((84, 84, 4)) and not is_small_image((100,))


def test_a_head_the_conv_network_lacks_is_one_sentence():
    with pytest.raises(QlearnError, match="--dueling cannot go with image observations"):
        DQNAgent(DQNConfig(dueling=True), qlearn.make("MinAtar/Breakout-v1").spec)


@pytest.mark.slow
def test_a_minatar_run_saves_and_reloads_its_conv_network(tmp_path):
    config = TrainConfig(env="MinAtar/Breakout-v1", algo="dqn", seeds=1, steps=600, episodes=10_000, eval_episodes=5,
                         eval_every=300, solve_episodes=3,
                         dqn={"hidden": (32,), "buffer_size": 1000, "learning_starts": 100, "batch_size": 16})
    run = qlearn.run(config, out=tmp_path / "run", progress=False)
    rebuilt = saved_network(tmp_path / "run", qlearn.make("MinAtar/Breakout-v1").spec)
    assert rebuilt == run.result.agent.network
    loaded = qlearn.load(tmp_path / "run")
    obs, _ = qlearn.make("MinAtar/Breakout-v1").reset(jax.random.key(1))
    q = run.result.agent.q_values(jax.tree.map(lambda x: x[0], run.result.evaluation_states.params), obs[None])
    assert loaded.act(np.asarray(obs)) == int(jnp.argmax(q[0]))
