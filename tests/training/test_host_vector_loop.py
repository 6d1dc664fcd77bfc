"""The vector host loop (`qlearn.training.host_deep_loop`) against single-env stepping, the
evaluation's default size on a host env, and `--num-envs` refusals."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from typer.testing import CliRunner

import qlearn
import qlearn.training.host_deep_loop as host_deep_loop
from qlearn.agents.dqn import DQNConfig
from qlearn.cli import app
from qlearn.errors import QlearnError
from qlearn.evaluation import HOST_EVAL_EPISODES, NATIVE_EVAL_EPISODES, default_eval_episodes

LANES, ENVS = 2, 3
SMALL_DQN = DQNConfig(hidden=(8,), batch_size=8, buffer_size=256, learning_starts=32, train_frequency=4,
                      gradient_steps=1, target_update=16, num_envs=ENVS)


def recording_vector_env(log: list):
    """`host_deep_loop.vector_env` that keeps every step's [N] actions in `log`."""
    original = host_deep_loop.vector_env

    def make(envs):
        vec = original(envs)
        step = vec.step

        def logged(actions):
            log.append(np.array(actions, copy=True))
            return step(actions)

        vec.step = logged
        return vec

    return make


def single_env_episodes(env_id: str, seed: int, actions: np.ndarray) -> list[tuple[int, float, int]]:
    """Play `actions` [T] in one fresh env reset with `seed` once (then unseeded, as a vector
    env's autoreset does): (step at which it ended, return, length) of each finished episode."""
    env = gymnasium.make(env_id)
    env.reset(seed=seed)
    episodes, total, length = [], 0.0, 0
    for t, action in enumerate(actions):
        _, reward, terminated, truncated, _ = env.step(int(action))
        total += float(np.float32(reward))
        length += 1
        if terminated or truncated:
            episodes.append((t, total, length))
            env.reset()
            total, length = 0.0, 0
    env.close()
    return episodes


@pytest.mark.parametrize("env_id", ["CartPole-v1", "LunarLander-v3"])
def test_vector_loop_episodes_equal_single_env_stepping(env_id, monkeypatch):
    """Every lane's metrics rows, episode by episode, are the episodes its E sub-envs play when
    each is stepped alone with the same seed and the same actions (in the order they end; sub-env
    `l * E + e` is reset with seed `seed * 1_000_003 + l * E + e`)."""
    if env_id.startswith("Lunar"):
        pytest.importorskip("Box2D")
    log: list = []
    monkeypatch.setattr(host_deep_loop, "vector_env", recording_vector_env(log))
    env = qlearn.make(gymnasium.make(env_id))  # a Gymnasium env object: the host loop even for CartPole
    seed = 3
    result = qlearn.train(env=env, algo="dqn", seeds=LANES, seed=seed, steps=900, episodes=10_000, dqn=SMALL_DQN,
                          epsilon=0.5, solve_episodes=1, eval_every=10_000)
    actions = np.stack(log)  # [T, L * E]: the training vector env's steps only (evaluations make their own)
    assert actions.shape[1] == LANES * ENVS
    metrics = np.asarray(result.lanes.metrics)
    done = np.asarray(result.lanes.agent.episode)  # episodes each lane finished
    for lane in range(LANES):
        played = []
        for e in range(ENVS):
            index = lane * ENVS + e
            played += [(t, index, total, length)
                       for t, total, length in single_env_episodes(env_id, seed * 1_000_003 + index, actions[:, index])]
        played.sort()  # by the step they ended at, then by sub-env, as the loop files them
        assert int(done[lane]) == len(played) > ENVS
        rows = metrics[lane, :len(played)]
        np.testing.assert_array_equal(rows[:, 0], np.float32([p[2] for p in played]))  # returns
        np.testing.assert_array_equal(rows[:, 1], [p[3] for p in played])  # lengths


def test_evaluation_after_training_plays_the_host_default(tmp_path):
    """A host env's run evaluates 100 greedy episodes per seed unless told otherwise (a native
    env's 1,000), and its config keeps the number."""
    pytest.importorskip("Box2D")
    assert default_eval_episodes(qlearn.make("LunarLander-v3")) == HOST_EVAL_EPISODES == 100
    assert default_eval_episodes(qlearn.make("CartPole-v1")) == NATIVE_EVAL_EPISODES == 1000
    out = tmp_path / "run"
    args = ["train", "LunarLander-v3", "--algo", "dqn", "--seeds", "1", "--steps", "200", "--hidden", "8",
            "--learning-starts", "100", "--buffer-size", "256", "--batch-size", "8", "--solve-episodes", "1",
            "--out", str(out), "--json"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert json.loads((out / "summary.json").read_text())["eval"]["episodes"] == HOST_EVAL_EPISODES
    assert json.loads((out / "run.json").read_text())["config"]["eval_episodes"] == HOST_EVAL_EPISODES


def test_evaluate_from_python_plays_the_envs_default_size():
    """`qlearn.evaluate(result)` without `episodes` plays 100 greedy episodes
    per seed on a host env (Gymnasium's CartPole stepped on the host) and 1,000 on a native one."""
    host = qlearn.train(env=qlearn.make(gymnasium.make("CartPole-v1")), algo="random", seeds=1, episodes=2)
    assert qlearn.evaluate(host)["episodes"] == HOST_EVAL_EPISODES
    native = qlearn.train(env="CartPole-v1", algo="random", seeds=1, episodes=2)
    assert qlearn.evaluate(native)["episodes"] == NATIVE_EVAL_EPISODES
    assert qlearn.evaluate(native, episodes=7)["episodes"] == 7


def test_num_envs_bad_values_are_sentences():
    runner = CliRunner()
    for value, says in (("0", "num_envs must be a whole number >= 1, got 0."),
                        ("-3", "num_envs must be a whole number >= 1, got -3.")):
        out = runner.invoke(app, ["train", "CartPole-v1", "--algo", "dqn", "--num-envs", value, "--steps", "100"])
        assert out.exit_code != 0
        assert says in out.output and "Traceback" not in out.output


def test_too_many_host_envs_is_one_sentence():
    env = qlearn.make(gymnasium.make("CartPole-v1"))
    with pytest.raises(QlearnError, match=r"^num_envs 3000 x 2 lanes is 6,000 Gymnasium envs"):
        qlearn.train(env=env, algo="dqn", seeds=2, steps=100, dqn=dict(num_envs=3000, buffer_size=30_000))


@pytest.mark.slow  # 5 seeds x 100,000 LunarLander steps: about 30 minutes on a 2-core CPU
def test_lunarlander_preset_solves_four_of_five_seeds(tmp_path):
    """The default `--algo dqn` preset on LunarLander-v3 reaches Gymnasium's threshold (fresh
    greedy mean >= 200 over 100 episodes) on at least 4 of 5 seeds."""
    pytest.importorskip("Box2D")
    from qlearn.presets import DEFAULT_PRESETS

    assert DEFAULT_PRESETS["LunarLander-v3"] == "lunarlander"
    out = tmp_path / "lander"
    result = CliRunner().invoke(app, ["train", "LunarLander-v3", "--algo", "dqn", "--seeds", "5", "--out", str(out),
                                      "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["preset"] == "lunarlander" and summary["eval"]["episodes"] == 100
    assert sum(summary["eval"]["per_seed_solved"]) >= 4
