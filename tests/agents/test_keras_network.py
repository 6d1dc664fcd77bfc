"""A Keras 3 model as the Q-network (the `qlearn[keras]` extra), through the real compiled loop.

The Keras twin of chapter 5's Q-network must learn exactly what the built-in Flax `Linear` learns;
a small Keras MLP must learn the chain's values like the built-in DQN; every seed must start from
its own weights; non-trainable weights must come out of training as they went in; and a saved run
must load back with the same Keras model and act as trained.
"""

import os

os.environ["KERAS_BACKEND"] = "jax"  # before anything imports keras

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

keras = pytest.importorskip("keras")
if keras.backend.backend() != "jax":
    pytest.skip(f"keras was imported earlier on its {keras.backend.backend()!r} backend", allow_module_level=True)

import qlearn  # noqa: E402
from qlearn.agents.keras_network import KerasQNetwork  # noqa: E402
from qlearn.errors import QlearnError  # noqa: E402
from qlearn.runs import save_result  # noqa: E402
from qlearn.training import BLOCK_STEPS, train  # noqa: E402

from test_dqn_probes import q_tables, small_dqn  # noqa: E402
from test_probe_learning import CHAIN, ONE_STEP  # noqa: E402

layers = keras.layers


def mlp(n_inputs: int, n_actions: int, hidden: int = 32, batch_norm: bool = False) -> keras.Model:
    """Dense(hidden, relu) [-> BatchNormalization] -> Dense(n_actions), for one-hot inputs."""
    middle = [layers.BatchNormalization()] if batch_norm else []
    return keras.Sequential([keras.Input((n_inputs,)), layers.Dense(hidden, activation="relu"), *middle,
                             layers.Dense(n_actions)])


def with_moving_statistics(model: keras.Model, mean: float, variance: float) -> keras.Model:
    """`model` with its BatchNormalization's moving mean and variance set (non-trainable weights)."""
    batch_norm = next(layer for layer in model.layers if isinstance(layer, layers.BatchNormalization))
    batch_norm.moving_mean.assign(np.full(batch_norm.moving_mean.shape, mean, np.float32))
    batch_norm.moving_variance.assign(np.full(batch_norm.moving_variance.shape, variance, np.float32))
    return model


def initial_params(network: KerasQNetwork, n_inputs: int, seeds: int = 3, seed: int = 0):
    """(trainable, non_trainable) of `seeds` lanes, initialised as the loop does (jit of vmap)."""
    keys = jax.random.split(jax.random.key(seed), seeds)
    return jax.jit(jax.vmap(lambda k: network.init(k, np.zeros((1, n_inputs), np.float32))))(keys)


def test_keras_twin_of_the_linear_q_network_learns_exactly_the_same():
    # Chapter 5's Q-network in Keras: one bias-free zero-initialised Dense on one-hot states.
    model = keras.Sequential([keras.Input((1,)), layers.Dense(1, use_bias=False, kernel_initializer="zeros")])
    common = dict(env=ONE_STEP, algo="q-network", episodes=50, seeds=3, gamma=0.9, epsilon=0.1,
                  chunk_steps=BLOCK_STEPS)
    keras_q = q_tables(train(network=KerasQNetwork(model), **common))[:, 0, 0]
    flax_q = q_tables(train(**common))[:, 0, 0]
    np.testing.assert_allclose(keras_q, 1 - 0.9**50, rtol=1e-5)  # Q_n = 1 - (1 - lr)^n, lr 0.1
    np.testing.assert_allclose(keras_q, flax_q, rtol=1e-5)


@pytest.fixture(scope="module")
def chain_run():
    """A Keras MLP with BatchNormalization (moving statistics 0.5 and 4) trained as a DQN on the chain."""
    model = with_moving_statistics(mlp(2, 1, batch_norm=True), mean=0.5, variance=4.0)
    network = KerasQNetwork(model)
    result = train(env=CHAIN, algo="dqn", steps=3000, episodes=3000, seeds=2, gamma=0.9, epsilon=0.5,
                   dqn=small_dqn(), network=network, chunk_steps=BLOCK_STEPS)
    return network, result


def test_keras_mlp_dqn_learns_the_chain_values(chain_run):
    # Q(s0) = gamma * 1 = 0.9, Q(s1) = 1, as test_dqn_options_learn_the_chain_values asks of the MLP.
    _, result = chain_run
    np.testing.assert_allclose(q_tables(result)[:, :, 0], [[0.9, 1.0]] * 2, atol=0.05)


def test_training_leaves_non_trainable_weights_alone(chain_run):
    network, result = chain_run
    trained, frozen = result.agent_states.params
    start_trained, start_frozen = initial_params(network, 2, seeds=2)
    assert len(frozen) == 2  # the moving mean and variance
    for after, before in zip(frozen, start_frozen):
        np.testing.assert_array_equal(np.asarray(after), np.asarray(before))
    np.testing.assert_array_equal(np.asarray(frozen[0]), 0.5)
    np.testing.assert_array_equal(np.asarray(frozen[1]), 4.0)
    assert any(not np.allclose(a, b) for a, b in zip(trained, start_trained))  # while the rest learned
    # ... and the model reads them: other statistics give other Q-values.
    obs = np.eye(2, dtype=np.float32)
    lane = jax.tree.map(lambda x: x[0], result.agent_states.params)
    shifted = (lane[0], [lane[1][0] + 1.0, lane[1][1]])
    assert not np.allclose(network.apply(lane, obs), network.apply(shifted, obs))


def test_every_seed_starts_from_its_own_weights():
    network = KerasQNetwork(mlp(4, 2, hidden=16))
    trainable, _ = initial_params(network, 4)
    kernel, bias = np.asarray(trainable[0]), np.asarray(trainable[1])
    assert kernel.shape == (3, 4, 16)
    assert not np.allclose(kernel[0], kernel[1]) and not np.allclose(kernel[1], kernel[2])
    np.testing.assert_array_equal(bias, 0.0)  # zeros stay zeros
    limit = np.sqrt(6 / (4 + 16))  # the layer's own initializer (Glorot uniform) drew them
    assert np.all(np.abs(kernel) <= limit) and kernel.std() > limit / 3
    again, _ = initial_params(network, 4)  # the same seeds give the same weights
    np.testing.assert_array_equal(np.asarray(again[0]), kernel)
    other, _ = initial_params(network, 4, seed=1)
    assert not np.allclose(np.asarray(other[0]), kernel)


def test_reinit_false_starts_every_seed_from_the_models_weights():
    model = mlp(4, 2, hidden=16)
    trainable, _ = initial_params(KerasQNetwork(model, reinit=False), 4)
    for lane in range(3):
        np.testing.assert_array_equal(np.asarray(trainable[0][lane]), np.asarray(model.layers[0].kernel.value))


def test_a_trainable_weight_without_a_known_initializer_is_refused():
    class Scale(layers.Layer):
        def build(self, input_shape):
            self.w = self.add_weight(shape=(input_shape[-1],), initializer="random_normal")

        def call(self, x):
            return x * self.w

    model = keras.Sequential([keras.Input((2,)), Scale(), layers.Dense(1)])
    with pytest.raises(QlearnError, match="cannot find the initializer.*reinit=False"):
        initial_params(KerasQNetwork(model), 2)
    trainable, _ = initial_params(KerasQNetwork(model, reinit=False), 2)
    assert np.asarray(trainable[0]).shape == (3, 2)


def test_saved_run_loads_back_with_the_keras_model_and_acts_the_same(tmp_path):
    def model():
        return with_moving_statistics(mlp(16, 4, hidden=8, batch_norm=True), mean=0.25, variance=2.0)

    result = train(env="FrozenLake-v1", algo="dqn", steps=500, episodes=500, seeds=2, gamma=0.9,
                   dqn=small_dqn(hidden=(8,)), network=KerasQNetwork(model()), chunk_steps=BLOCK_STEPS)
    save_result(result, tmp_path, None)
    with pytest.raises(QlearnError, match="pass it again"):
        qlearn.load(tmp_path, params="final")
    loaded = qlearn.load(tmp_path, network=KerasQNetwork(model()), params="final")
    for saved, back in zip(jax.tree.leaves(result.agent_states.params), jax.tree.leaves(loaded.agent_states.params)):
        np.testing.assert_array_equal(np.asarray(saved), np.asarray(back))
    assert isinstance(loaded.agent_states.params, tuple) and len(loaded.agent_states.params[1]) == 2
    np.testing.assert_allclose(loaded.qtable, q_tables(result), rtol=1e-6)
    greedy = q_tables(result).argmax(axis=-1)
    for lane in range(2):
        for state in range(16):
            if np.sum(q_tables(result)[lane, state] == q_tables(result)[lane, state].max()) == 1:
                assert loaded.act(state, lane=lane) == greedy[lane, state]


def test_keras_missing_or_on_another_backend_is_one_clear_sentence(monkeypatch):
    model = mlp(2, 1)
    monkeypatch.setattr(keras.backend, "backend", lambda: "torch")
    with pytest.raises(QlearnError, match="KERAS_BACKEND"):
        KerasQNetwork(model)
    monkeypatch.undo()
    monkeypatch.setitem(__import__("sys").modules, "keras", None)  # what `import keras` does when absent
    with pytest.raises(QlearnError, match=r"pip install 'qlearn\[keras\]'"):
        KerasQNetwork(model)


def test_params_without_non_trainables_round_trip_through_flax_serialization():
    from flax import serialization

    params = jax.tree.map(np.asarray, initial_params(KerasQNetwork(mlp(3, 2, hidden=4)), 3, seeds=2))
    assert params[1] == []
    back = serialization.from_bytes(params, serialization.to_bytes(params))
    assert isinstance(back, tuple) and back[1] == [] and len(back[0]) == 4
    for saved, restored in zip(params[0], back[0]):
        np.testing.assert_array_equal(saved, restored)
