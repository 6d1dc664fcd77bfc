"""Deep Q-learning end to end: `qlearn train CartPole-v1 --algo dqn`, the run folder, `qlearn.load`
acting on Gymnasium's own CartPole, `qlearn watch` recording it, and the bad inputs refused."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest

import qlearn
from test_cli import assert_refused, run, run_json

RANDOM_CARTPOLE = 22.0  # the random policy's mean return on CartPole-v1


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("deep-cli")


@pytest.fixture(scope="module")
def cartpole_run(workdir):
    """The tuned preset for 15,000 steps on 2 seeds: far from solved, far above random."""
    summary = run_json("train", "CartPole-v1", "--algo", "dqn", "--seeds", "2", "--steps", "15000",
                       "--eval-episodes", "50", "--out", workdir / "cartpole", cwd=workdir)
    return summary


def test_dqn_on_cartpole_learns_and_reports_the_deep_summary(cartpole_run):
    summary = cartpole_run
    assert summary["algo"] == "dqn" and summary["preset"] == "cartpole" and summary["steps"] == 15000
    assert summary["env_steps"] == 2 * 15000 or summary["stopped_early"]
    evaluation = summary["eval"]
    assert len(evaluation["per_seed_solved"]) == 2
    assert all(isinstance(flag, bool) for flag in evaluation["per_seed_solved"])
    assert evaluation["per_seed_solved"] == [r >= 475 for r in evaluation["per_seed_mean_return"]]
    assert summary["random"]["mean_return"] == pytest.approx(RANDOM_CARTPOLE, abs=3)
    # Clearly learned: every seed's best network balances several times longer than random.
    assert min(evaluation["per_seed_mean_return"]) > 4 * RANDOM_CARTPOLE
    assert summary["wall_seconds"] >= summary["compile_seconds"] + summary["train_seconds"]
    assert len(summary["best_eval_return"]) == 2


def test_saved_network_acts_on_gymnasium_cartpole(cartpole_run, workdir):
    folder = workdir / "cartpole"
    info = json.loads((folder / "network.json").read_text())
    assert info["network"]["kind"] == "mlp" and info["n_lanes"] == 2
    loaded = qlearn.load(folder)
    env = gymnasium.make("CartPole-v1")
    returns = []
    for episode in range(3):
        obs, _ = env.reset(seed=100 + episode)
        total, done = 0.0, False
        while not done:
            action = loaded.act(obs, lane=0)
            assert action in (0, 1)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, done = total + reward, terminated or truncated
        returns.append(total)
    assert np.mean(returns) > 4 * RANDOM_CARTPOLE
    # The loaded network is the saved best one: its greedy action is the argmax of its Q-values.
    state = __import__("jax").tree.map(lambda x: x[0], loaded.agent_states)
    obs = np.array([0.01, -0.2, 0.03, 0.3], np.float32)
    q = np.asarray(loaded.agent.q_values(state.params, obs[None]))[0]
    assert loaded.act(obs) == int(np.argmax(q))


def test_watch_records_a_gif_and_an_mp4(cartpole_run, workdir):
    for flag, name in (("--gif", "cartpole.gif"), ("--mp4", "cartpole.mp4")):
        summary = run_json("watch", workdir / "cartpole", flag, workdir / name, "--max-steps", "30", cwd=workdir)
        assert summary["episodes"][0]["length"] <= 30
        assert (workdir / name).stat().st_size > 1000
    import imageio.v2 as imageio

    # Gymnasium's own renderer drew the frames (600 x 400 RGB); the GIF writer may merge frames
    # that did not change, so there are at most one per step and the start.
    frames = imageio.mimread(workdir / "cartpole.gif")
    assert 2 <= len(frames) <= 31 and frames[0].shape[:2] == (400, 600)


def test_tabular_agent_on_discretized_cartpole(workdir):
    summary = run_json("train", "CartPole-v1", "--algo", "q-learning", "--discretize", "1,1,6,6", "--episodes", "400",
                       "--seeds", "2", "--gamma", "0.99", "--alpha", "0.2", "--eval-episodes", "50",
                       "--out", workdir / "binned", cwd=workdir)
    assert summary["eval"]["mean_return"] > RANDOM_CARTPOLE
    loaded = qlearn.load(workdir / "binned")
    assert loaded.config.wrappers[0]["kind"] == "discretize"
    obs, _ = gymnasium.make("CartPole-v1").reset(seed=0)
    assert loaded.act(obs) in (0, 1)


@pytest.mark.parametrize("args, phrases", [
    (["CartPole-v1", "--algo", "q-learning"], ["continuous observation", "discretize"]),
    (["Pendulum-v1", "--algo", "dqn"], ["continuous action", "discrete"]),
    (["CartPole-v1", "--algo", "dqn", "--batch-size", "64", "--buffer-size", "32"], ["larger than buffer_size"]),
    (["CartPole-v1", "--algo", "dqn", "--hidden", "0"], ["--hidden", "at least 1 unit"]),
    (["CartPole-v1", "--algo", "dqn", "--learning-rate", "0"], ["learning_rate must be > 0"]),
    (["CartPole-v1", "--algo", "dqn", "--learning-rate", "-0.1"], ["learning_rate must be > 0"]),
    (["Taxi-v4", "--double"], ["--double", "--algo dqn"]),
    (["CartPole-v1", "--algo", "dqn", "--preset", "nope"], ["unknown preset", "cartpole"]),
])
def test_bad_deep_input_is_refused_with_one_sentence(args, phrases, workdir):
    assert_refused(run("train", *args, cwd=workdir), *phrases)
