"""float64 Q-tables (`q_dtype`, issue 17): the TD update in float64 against one worked out in NumPy,
a float64 run's files, load, evaluation and exact resume, x64 mode scoped to the run, and the
refusal for agents without a Q-table. The float32 default is covered, unchanged, everywhere else."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qlearn
from qlearn import agents
from qlearn.agents.base import Transition
from qlearn.envs.core import EnvSpec
from qlearn.errors import QlearnError, RunInterrupted
from qlearn.evaluation import EvaluationInBackground, evaluate_states
from qlearn.precision import q_precision
from qlearn.training import TrainConfig, run
from qlearn.training.config import validate

# Q-values as chapter 4's gamma 0.1 leaves them: all near -1.11, apart only in their last digits,
# which float32 (spacing 1.2e-7 at 1.1) cannot hold.
Q = np.array([[-1.1111111111, -1.1111111000, -1.1111100000],
              [-1.1111111112, -1.1111111111111, -1.1111111113]])
REWARD = -1.0
# The agent's schedules hold its hyperparameters as float32 numbers; its arithmetic is the table's.
ALPHA, GAMMA = float(np.float32(0.1)), float(np.float32(0.1))
SPEC = EnvSpec("two-state", n_actions=3, n_states=2)
# FrozenLake, 2 seeds, one block per chunk: several chunks in a second of training.
SMALL = dict(env="FrozenLake-v1", episodes=150, seeds=2, gamma=0.9, epsilon=0.1, eval_episodes=20,
             chunk_steps=256, q_dtype="float64")


def learned(rule: str, q_dtype: str, u: float = 0.0, **options):
    """Q (and Double Q's table B) after one update of Q(0, 1) from s' = 1, reward -1."""
    agent = agents.make_agent(rule, alpha=0.1, gamma=0.1, epsilon=0.2, q_dtype=q_dtype, **options)
    with q_precision(agent):
        state = agent.init(jax.random.key(0), SPEC)
        table = jnp.asarray(Q, state.q.dtype)
        state = state.replace(q=table, q2=None if state.q2 is None else table[::-1])
        t = Transition(obs=jnp.int32(0), action=jnp.int32(1), reward=jnp.float32(REWARD), next_obs=jnp.int32(1),
                       terminated=jnp.bool_(False), truncated=jnp.bool_(False), next_action=jnp.int32(-1),
                       mask=jnp.float32(1.0))
        after = agent.learn(state, t, u)
        return np.asarray(after.q), None if after.q2 is None else np.asarray(after.q2)


def by_hand(target_of_next_row) -> np.ndarray:
    """Q with Q(0, 1) += alpha * (r + gamma * target(Q[1]) - Q(0, 1)), in float64."""
    expected = Q.copy()
    expected[0, 1] += ALPHA * (REWARD + GAMMA * target_of_next_row(Q[1]) - Q[0, 1])
    return expected


def test_a_float64_q_learning_update_is_the_hand_computed_one_and_float32_is_not():
    expected = by_hand(np.max)
    q64, _ = learned("q-learning", "float64")
    assert q64.dtype == np.float64
    np.testing.assert_allclose(q64, expected, rtol=0, atol=1e-12)
    q32, _ = learned("q-learning", "float32")
    assert np.abs(q32 - expected).max() > 1e-9  # float32 cannot even hold the table


def test_a_float64_expected_sarsa_update_weighs_the_next_row_in_float64():
    # epsilon-greedy with epsilon 0.2 (as float32 holds it) over 3 actions: epsilon / 3 each, plus
    # 1 - epsilon on the best (action 1)
    epsilon = float(np.float32(0.2))
    probs = np.full(3, epsilon / 3) + np.array([0.0, 1 - epsilon, 0.0])
    q64, _ = learned("expected-sarsa", "float64")
    np.testing.assert_allclose(q64, by_hand(lambda row: probs @ row), rtol=0, atol=1e-12)


def test_a_float64_double_q_update_values_table_a_choice_with_table_b():
    q_a, q_b = Q, Q[::-1]
    expected = Q.copy()  # coin 0 < 0.5: table A moves toward B's value of A's choice at s' = 1
    expected[0, 1] += ALPHA * (REWARD + GAMMA * q_b[1, np.argmax(q_a[1])] - Q[0, 1])
    new_a, new_b = learned("double-q", "float64", u=0.0)
    np.testing.assert_allclose(new_a, expected, rtol=0, atol=1e-12)
    assert new_b.dtype == np.float64 and np.array_equal(new_b, q_b)


def test_float64_is_refused_for_agents_without_a_q_table():
    for algo in ("dqn", "q-network", "random"):
        with pytest.raises(QlearnError, match=rf"q_dtype float64 is a Q-table's precision, and {algo} has no "
                                              r"Q-table; drop --q-dtype, or use a tabular algo"):
            validate(TrainConfig(algo=algo, q_dtype="float64"))
    with pytest.raises(QlearnError, match=r"q_dtype must be 'float32' or 'float64', got 'float16'"):
        validate(TrainConfig(q_dtype="float16"))


@pytest.fixture(scope="module")
def float64_run(tmp_path_factory):
    """An uninterrupted float64 run of SMALL, in this process."""
    return run(TrainConfig(**SMALL), out=tmp_path_factory.mktemp("runs") / "whole", progress=False)


def test_a_float64_run_keeps_x64_mode_to_itself(float64_run):
    lanes = float64_run.result.lanes
    assert lanes.agent.q.dtype == jnp.float64 and lanes.metrics.dtype == jnp.float32  # metrics stay float32
    assert np.load(float64_run.path / "qtable.npy").dtype == np.float64
    assert not jax.config.jax_enable_x64 and jnp.zeros(1).dtype == jnp.float32  # the caller's JAX unchanged


def test_a_float64_run_loads_and_evaluates_as_it_was_evaluated(float64_run):
    loaded = qlearn.load(float64_run.path)
    assert loaded.agent_states.q.dtype == jnp.float64 and loaded.qtable.dtype == np.float64
    assert np.array_equal(loaded.qtable, np.load(float64_run.path / "qtable.npy"))
    seed = SMALL.get("seed", 0) + 1
    assert qlearn.evaluate(loaded, episodes=20, seed=seed).to_dict() == float64_run.summary.eval.to_dict()
    result = float64_run.result
    fresh = evaluate_states(result.env, result.agent, result.evaluation_states, episodes=20, seed=seed,
                            max_abs_dq=result.chunk_log[-1]["max_abs_dq_per_lane"])
    assert fresh.to_dict() == float64_run.summary.eval.to_dict()


def test_a_float64_run_resumes_to_the_uninterrupted_bytes(float64_run, tmp_path):
    def ctrl_c_after_two_chunks(result):
        if len(result.chunk_log) == 2:
            raise KeyboardInterrupt  # what the first Ctrl-C does after the running chunk

    path = tmp_path / "interrupted"
    with pytest.raises(RunInterrupted):
        run(TrainConfig(**SMALL), out=path, progress=False, on_chunk=ctrl_c_after_two_chunks)
    resumed = run(resume=path, progress=False)
    assert resumed.result.lanes.agent.q.dtype == jnp.float64
    assert len(resumed.result.chunk_log) == len(float64_run.result.chunk_log) > 2
    for name in ("metrics.csv", "qtable.npy"):
        assert (path / name).read_bytes() == (float64_run.path / name).read_bytes(), name
    assert resumed.summary.eval.to_dict() == float64_run.summary.eval.to_dict()


def test_a_float32_checkpoint_is_refused_by_a_float64_config(float64_run, tmp_path):
    """A checkpoint's dtypes are checked against the config's: one sentence, not a silent cast."""
    from qlearn.runs import load_checkpoint, save_checkpoint
    from qlearn.training.build import prepare

    float32 = qlearn.train(TrainConfig(**{**SMALL, "q_dtype": "float32", "episodes": 5}))
    save_checkpoint(float32, tmp_path)
    config = dataclasses.replace(float32.config, q_dtype="float64")
    env, _, agents64 = prepare(config)
    with pytest.raises(QlearnError, match=r"is float32\[2, 16, 4\], the run needs float64\[2, 16, 4\]"):
        load_checkpoint(tmp_path, config, env, agents64)


def test_the_evaluation_compiled_in_the_background_tells_apart_values_float32_ties(float64_run):
    """The background thread enters x64 mode too: compiled without it, the program casts the
    float64 rows to float32, where Q-values 1e-10 apart tie and the greedy policy is uniform."""
    result = float64_run.result
    with q_precision(result.agent):
        q = jnp.full(result.lanes.agent.q.shape, -1.11, jnp.float64).at[..., 2].add(1e-10)
        states = result.lanes.agent.replace(q=q)
    program = EvaluationInBackground(result.env, result.agent, states, episodes=3)
    with q_precision(result.agent):
        _, probs, _ = program(states, 0)
    assert np.array_equal(np.asarray(probs), np.broadcast_to(np.eye(4)[2], q.shape))  # all on action 2
