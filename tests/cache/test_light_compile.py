"""The programs compiled with `light_compiler_options` (LLVM level 1) compute the bytes XLA's default
level computes: the lanes' start of each kind of agent, and the greedy rollouts."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from qlearn.cache import programs
from qlearn.evaluation import rollouts
from qlearn.presets import apply_preset
from qlearn.training import TrainConfig
from qlearn.training.build import prepare, resolve_config
from qlearn.training.kinds import kind_of
from qlearn.training.lanes import init_lane, initial_lanes, lane_keys


def leaves_bytes(tree) -> list[bytes]:
    """Every leaf's bytes (keys as their key data)."""
    as_data = lambda x: jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x  # noqa: E731
    return [np.asarray(as_data(x)).tobytes() for x in jax.tree.leaves(tree)]


def prepared(env_id: str, algo: str, preset: str | None):
    config = TrainConfig(env=env_id, algo=algo, seeds=3, seed=7, episodes=50, eval_episodes=0)
    config = resolve_config(apply_preset(config, preset) if preset else config, None, {})
    env, _, agents = prepare(config, None, None, None)
    return config, env, agents, kind_of(config)


def test_the_light_options_lower_the_optimisation_level_on_a_cpu():
    assert programs.light_compiler_options() == {"xla_backend_optimization_level": 1}


@pytest.mark.parametrize("env_id, algo, preset", [
    ("Taxi-v4", "q-learning", None),
    ("CartPole-v1", "dqn", "cartpole"),
    ("CartPole-v1", "pqn", "pqn-cartpole"),
])
def test_lanes_start_with_the_bytes_the_default_compile_gives(env_id, algo, preset):
    config, env, agents, kind = prepared(env_id, algo, preset)
    lanes = initial_lanes(config, env, agents, kind)  # compiled with light_compiler_options
    params = env.default_params
    start = jax.vmap(lambda k: init_lane(env, agents[0], kind, params, k, config.episodes))
    keys = lane_keys(config, 1)
    default = jax.jit(start).lower(keys).compile()(keys)  # XLA's default options
    assert leaves_bytes(lanes) == leaves_bytes(default)


def test_greedy_rollouts_give_the_bytes_the_default_compile_gives():
    config, env, agents, kind = prepared("CartPole-v1", "dqn", "cartpole")
    states = initial_lanes(config, env, agents, kind).agent
    keys = jax.random.split(jax.random.key(3), 3)
    play = jax.vmap(lambda s, k: rollouts(env, agents[0], s, env.default_params, k, 20)["return"])
    light = jax.jit(play).lower(states, keys).compile(programs.light_compiler_options())(states, keys)
    default = jax.jit(play).lower(states, keys).compile()(states, keys)
    assert leaves_bytes(light) == leaves_bytes(default)
