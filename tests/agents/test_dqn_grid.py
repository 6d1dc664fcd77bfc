"""A grid over a deep agent's numeric hyperparameters is one compiled program; over its structure,
one program per structure.

The ground truth of "one program, lanes = points x seeds" is that each lane of a grid is exactly
the run of its point alone: same seed, same hyperparameters, the same numbers bit for bit. The
probes check that every lane learns with its own numbers (the Q-network's closed form differs
per learning rate).
"""

import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import monitoring

import qlearn.training.driver as driver
from qlearn.agents.replay import replay_add, replay_init, replay_sample
from qlearn.errors import QlearnError
from qlearn.training import BLOCK_STEPS, initial_lanes, kind_of, prepare, resolve_config, train
from qlearn.training.chunks import make_chunk

from test_dqn_probes import q_tables, small_dqn
from test_probe_learning import CHAIN, ONE_STEP

# A short CartPole DQN: enough gradient steps (500) for the lanes to part ways, little compile.
CARTPOLE = dict(env="CartPole-v1", algo="dqn", steps=600, seeds=2, chunk_steps=1024, solve_episodes=1,
                hidden=(16,), buffer_size=1000, batch_size=32, learning_starts=100, target_update=100)
LR_GAMMA = dict(learning_rate=[1e-3, 3e-3], gamma=[0.95, 0.99])
# A chain probe grid over the target network's numbers; target_update 0 is no target network.
CHAIN_RUN = dict(env=CHAIN, algo="dqn", steps=500, episodes=500, seeds=2, gamma=0.9, epsilon=0.5,
                 chunk_steps=BLOCK_STEPS)
TARGET_GRID = dict(tau=[0.1, 1.0], target_update=[0, 20])


def count_chunk_compiles(monkeypatch) -> list[int]:
    """Make the driver's `compile_chunk` record how many XLA programs each of its calls compiled (on
    the calling thread: the greedy evaluation compiles in a thread of its own meanwhile)."""
    counts = []
    original = driver.compile_chunk

    def counting(*args, **kwargs):
        caller, compiled = threading.current_thread(), []

        def listener(event, duration, **fields):
            if event == "/jax/core/compile/backend_compile_duration" and threading.current_thread() is caller:
                compiled.append(fields.get("fun_name"))

        monitoring.register_event_duration_secs_listener(listener)
        try:
            return original(*args, **kwargs)
        finally:
            monitoring.unregister_event_duration_listener(listener)
            counts.append(len(compiled))

    monkeypatch.setattr(driver, "compile_chunk", counting)
    return counts


def lane_learning_rates(result) -> np.ndarray:
    """[L] the learning rate injected into each lane's optimiser state."""
    found = [leaf for path, leaf in jax.tree_util.tree_flatten_with_path(result.agent_states.opt_state)[0]
             if "learning_rate" in jax.tree_util.keystr(path)]
    assert len(found) == 1
    return np.asarray(found[0])


def assert_lanes_equal(grid, lanes: slice, single) -> None:
    """The grid's `lanes` hold the single run's episodes exactly and its network parameters to
    float32 rounding.

    Why not bit for bit: XLA may sum a matrix product of 4 lanes at once in another order than
    that of 1 lane alone (the single run's 2 seeds sit on 2 CPU devices, one each), which moves a
    parameter by ~3e-8 in 500 gradient steps. A lane trained with another point's numbers (a
    learning rate 3x larger or smaller, another gamma) is off by 1e-2 or more.
    """
    np.testing.assert_array_equal(np.asarray(grid.lanes.metrics)[lanes], np.asarray(single.lanes.metrics))
    for in_grid, alone in zip(jax.tree.leaves(grid.agent_states.params), jax.tree.leaves(single.agent_states.params)):
        np.testing.assert_allclose(np.asarray(in_grid)[lanes], np.asarray(alone), rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def cartpole_grid():
    with pytest.MonkeyPatch.context() as patch:
        counts = count_chunk_compiles(patch)
        result = train(**LR_GAMMA, **CARTPOLE)
    return result, counts


def test_a_2x2_grid_of_learning_rate_and_gamma_compiles_one_chunk_program(cartpole_grid):
    result, counts = cartpole_grid
    assert counts == [1]
    assert result.n_lanes == 4 * 2
    pairs = [(p["learning_rate"], p["gamma"]) for p in result.points]
    assert sorted(pairs) == sorted((lr, g) for lr in LR_GAMMA["learning_rate"] for g in LR_GAMMA["gamma"])
    np.testing.assert_array_equal(lane_learning_rates(result), np.float32(np.repeat([lr for lr, _ in pairs], 2)))
    np.testing.assert_array_equal(np.asarray(result.agent_states.gamma.start),
                                  np.float32(np.repeat([g for _, g in pairs], 2)))


@pytest.mark.parametrize("point", range(4))
def test_each_lane_of_the_grid_is_the_single_run_of_its_point(cartpole_grid, point):
    grid, _ = cartpole_grid
    values = grid.points[point]
    single = train(**{**CARTPOLE, "learning_rate": values["learning_rate"], "gamma": values["gamma"]})
    assert_lanes_equal(grid, slice(2 * point, 2 * point + 2), single)


@pytest.fixture(scope="module")
def target_grid():
    return train(**CHAIN_RUN, dqn=small_dqn(**TARGET_GRID))


# The two points off the grid's diagonal: lanes filed along the wrong axis would swap them.
@pytest.mark.parametrize("point", [1, 2])
def test_tau_and_target_update_lanes_are_their_single_runs(target_grid, point):
    values = target_grid.points[point]
    single = train(**CHAIN_RUN, dqn=small_dqn(tau=values["tau"], target_update=values["target_update"]))
    assert_lanes_equal(target_grid, slice(2 * point, 2 * point + 2), single)


def lowered_chunks(env, **dqn_fields) -> tuple[str, str]:
    """The chunk program's text (lowered, not compiled) for the first and the last grid point's agent."""
    config = resolve_config(None, env, dict(algo="dqn", steps=500, seeds=1, dqn=small_dqn(**dqn_fields)))
    env, _, agents = prepare(config, env)
    kind = kind_of(config)
    lanes = initial_lanes(config, env, agents, kind)
    lower = lambda agent: (jax.jit(make_chunk(env, agent, kind, config.episodes, BLOCK_STEPS, config.steps))  # noqa: E731
                           .lower(lanes, env.default_params, jnp.int32(1)).as_text())
    return lower(agents[0]), lower(agents[-1])


def test_agents_differing_only_in_numbers_lower_to_the_same_program():
    # Every numeric field at once: the first point and the last differ in all of them.
    first, last = lowered_chunks(CHAIN, learning_rate=[1e-3, 3e-2], tau=[1.0, 0.1], target_update=[20, 0],
                                 exploration_fraction=[0.1, 0.5], n_step=[1, 3])
    assert first == last
    # The comparison can fail: a layer size is structure.
    assert lowered_chunks(CHAIN, hidden=(32,))[0] != lowered_chunks(CHAIN, hidden=(16,))[0]


def test_an_exploration_fraction_grid_gives_each_lane_its_epsilon_schedule():
    config = resolve_config(None, CHAIN, dict(algo="dqn", steps=1000, seeds=2, epsilon=0.5,
                                              dqn=small_dqn(exploration_fraction=[0.1, 0.5])))
    env, _, agents = prepare(config, CHAIN)
    epsilon = initial_lanes(config, env, agents, kind_of(config)).agent.epsilon
    assert epsilon.kind == "linear"
    np.testing.assert_array_equal(np.asarray(epsilon.rate), [100.0, 100.0, 500.0, 500.0])


def test_the_q_network_learns_the_one_step_closed_form_in_every_lane_of_a_learning_rate_grid():
    # Chapter 5's Q-network is tabular Q-learning with alpha = learning rate: Q_n = 1 - (1 - lr)^n.
    rates = [0.05, 0.1, 0.3]
    result = train(env=ONE_STEP, algo="q-network", learning_rate=rates, episodes=30, seeds=2, gamma=0.9,
                   epsilon=0.1, chunk_steps=BLOCK_STEPS)
    expected = [1 - (1 - lr) ** 30 for lr in rates for _ in range(2)]
    np.testing.assert_allclose(q_tables(result)[:, 0, 0], expected, rtol=1e-5)


def test_a_dqn_learns_q_of_one_on_the_one_step_probe_in_every_lane_of_a_learning_rate_grid():
    result = train(env=ONE_STEP, algo="dqn", steps=1500, episodes=1500, seeds=2, gamma=0.9, epsilon=0.5,
                   dqn=small_dqn(learning_rate=[1e-3, 3e-3, 1e-2]), chunk_steps=BLOCK_STEPS)
    np.testing.assert_array_equal(lane_learning_rates(result), np.float32([1e-3, 1e-3, 3e-3, 3e-3, 1e-2, 1e-2]))
    np.testing.assert_allclose(q_tables(result)[:, 0, 0], 1.0, atol=0.05)


def test_an_n_step_grid_learns_the_chain_values_in_every_lane():
    result = train(**{**CHAIN_RUN, "steps": 3000, "episodes": 3000}, dqn=small_dqn(n_step=[1, 3]))
    assert result.agent.n_step_window == 3
    np.testing.assert_array_equal(np.asarray(result.agent_states.n_step), [1, 1, 3, 3])
    np.testing.assert_allclose(q_tables(result)[:, :, 0], [[0.9, 1.0]] * 4, atol=0.05)


def test_a_longer_window_sums_only_the_lanes_own_n_steps():
    # Eight steps of one env; an episode ends at t = 2 (terminated) and at t = 5 (truncated).
    t = jnp.arange(8)
    add = lambda buffer, t: (replay_add(buffer, t[None], jnp.int32([0]), (t + 1.0)[None], (t + 1)[None],  # noqa: E731
                                        (t == 2)[None], (t == 5)[None]), None)
    buffer = jax.jit(lambda: jax.lax.scan(add, replay_init(8, 1, (), jnp.int32), t)[0])()
    u = jnp.linspace(0.0, 0.99, 16)
    sample = jax.jit(lambda n, window: replay_sample(buffer, None, 16, n_step=n, gamma=0.9, uniforms=u,
                                                     window=window)[0], static_argnums=1)
    for n in (1, 2, 3):
        exact = replay_sample(buffer, None, 16, n_step=n, gamma=0.9, uniforms=u)[0]
        jax.tree.map(np.testing.assert_array_equal, sample(jnp.int32(n), 4), exact)


def test_a_hidden_grid_trains_one_program_per_layout_and_reports_each(monkeypatch):
    counts = count_chunk_compiles(monkeypatch)
    results = train(env=ONE_STEP, algo="dqn", steps=1500, episodes=1500, seeds=2, epsilon=0.5,
                    dqn=small_dqn(hidden=[(8,), (16, 16)], learning_rate=[1e-2]), chunk_steps=BLOCK_STEPS)
    assert isinstance(results, list) and len(results) == 2 and counts == [1, 1]
    for result, hidden in zip(results, [(8,), (16, 16)]):
        assert result.config.dqn.hidden == hidden and result.config.dqn.learning_rate == [1e-2]
        kernels = [leaf.shape[-1] for leaf in jax.tree.leaves(result.agent_states.params) if leaf.ndim == 3]
        assert kernels == [*hidden, 1]  # [L, in, out] kernels: the hidden layers, then one action
        np.testing.assert_allclose(q_tables(result)[:, 0, 0], 1.0, atol=0.05)


@pytest.mark.parametrize("fields, phrase", [
    ({"dueling": []}, "dueling is an empty list"),
    ({"learning_rate": []}, "grid has no points"),
    ({"learning_rate": [1e-3, -1.0]}, "learning_rate must be > 0, got -1.0"),
])
def test_bad_grids_are_refused_with_one_sentence(fields, phrase):
    with pytest.raises(QlearnError, match=phrase):
        train(env=CHAIN, algo="dqn", steps=100, dqn=small_dqn(**fields))


def test_resuming_a_structural_grid_is_refused():
    with pytest.raises(QlearnError, match="resume each value's run on its own"):
        train(env=CHAIN, algo="dqn", steps=100, dqn=small_dqn(dueling=[False, True]), resume=object())
