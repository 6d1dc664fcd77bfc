"""Resume is exact for deep agents (issue 14, item 1): a real `qlearn train` interrupted by SIGINT,
or killed by SIGKILL once its first checkpoint is on disk, then `--resume`d, ends with the same
bytes (params_best, params_final, metrics.csv) and the same best evaluation return as a run that
was never interrupted. Before the fix the best parameters and the evaluation key were not in the
checkpoint: a resumed CartPole DQN evaluated 206 against 461."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"
DQN = ["CartPole-v1", "--algo", "dqn", "--seeds", "2", "--steps", "6000", "--eval-every", "2000",
       "--learning-starts", "500", "--solve-episodes", "3", "--eval-episodes", "3"]
Q_NETWORK = ["Taxi-v4", "--algo", "q-network", "--seeds", "2", "--steps", "6000", "--eval-every", "2000",
             "--solve-episodes", "3", "--eval-episodes", "3"]
SAME_BYTES = ("params_best.msgpack", "params_final.msgpack", "metrics.csv")


def qlearn(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.Popen([sys.executable, "-m", "qlearn.cli", "train", *args, "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def finish(child: subprocess.Popen, status: int = 0) -> str:
    out, err = child.communicate(timeout=300)
    assert child.returncode == status, err
    assert "Traceback" not in err, err
    return out


def wait_for_checkpoint(folder: Path, child: subprocess.Popen) -> None:
    deadline = time.monotonic() + 240
    while not (folder / "checkpoint.npz").exists():
        assert child.poll() is None, child.stderr.read()
        assert time.monotonic() < deadline, "no checkpoint within 4 minutes"
        time.sleep(0.02)


def kill_after_first_checkpoint_and_resume(args: list[str], folder: Path) -> None:
    """Train `args` into `folder`, SIGKILL it once its first checkpoint and run.json are on disk,
    then `--resume` it to the end."""
    child = qlearn(*args, "--out", str(folder))
    wait_for_checkpoint(folder, child)
    while not (folder / "run.json").exists():  # the checkpoint is written first, then run.json
        time.sleep(0.01)
    child.kill()
    child.communicate(timeout=60)
    finish(qlearn(args[0], "--resume", str(folder)))


def best_eval_return(folder: Path) -> list[float]:
    return json.loads((folder / "summary.json").read_text())["best_eval_return"]


def assert_same_run(resumed: Path, whole: Path) -> None:
    for name in SAME_BYTES:
        assert (resumed / name).read_bytes() == (whole / name).read_bytes(), name
    assert best_eval_return(resumed) == best_eval_return(whole)
    assert json.loads((resumed / "run.json").read_text())["status"] == "finished"


@pytest.fixture(scope="module")
def whole_dqn(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("dqn") / "whole"
    finish(qlearn(*DQN, "--out", str(folder)))
    return folder


@pytest.mark.slow
def test_a_dqn_interrupted_by_ctrl_c_resumes_to_the_uninterrupted_run(whole_dqn, tmp_path):
    folder = tmp_path / "interrupted"
    child = qlearn(*DQN, "--out", str(folder))
    wait_for_checkpoint(folder, child)  # the first chunk is done, the second running
    child.send_signal(signal.SIGINT)
    finish(child, status=130)
    assert json.loads((folder / "run.json").read_text())["status"] == "running"
    finish(qlearn("CartPole-v1", "--resume", str(folder)))
    assert_same_run(folder, whole_dqn)


@pytest.mark.slow
def test_a_dqn_killed_after_its_first_checkpoint_resumes_to_the_uninterrupted_run(whole_dqn, tmp_path):
    folder = tmp_path / "killed"
    kill_after_first_checkpoint_and_resume(DQN, folder)
    assert_same_run(folder, whole_dqn)


@pytest.mark.slow
def test_a_q_network_on_taxi_interrupted_by_ctrl_c_resumes_to_the_uninterrupted_run(tmp_path):
    whole, folder = tmp_path / "whole", tmp_path / "interrupted"
    finish(qlearn(*Q_NETWORK, "--out", str(whole)))
    child = qlearn(*Q_NETWORK, "--out", str(folder))
    wait_for_checkpoint(folder, child)
    child.send_signal(signal.SIGINT)
    finish(child, status=130)
    finish(qlearn("Taxi-v4", "--resume", str(folder)))
    assert_same_run(folder, whole)


# PQN and the distributional DQNs (issue 21): a run killed after its first checkpoint resumes to
# the uninterrupted run's bytes. Tiny budgets: each run is a few rounds of 8 envs x 16 steps.
ISSUE_21 = {
    "pqn": ["CartPole-v1", "--algo", "pqn", "--seeds", "2", "--steps", "2048", "--eval-every", "512",
            "--num-envs", "8", "--train-frequency", "16", "--minibatches", "4", "--epochs", "2",
            "--solve-episodes", "3", "--eval-episodes", "3"],
    "c51": [*DQN, "--distributional", "c51", "--atoms", "11", "--v-min", "0", "--v-max", "100", "--double",
            "--n-step", "3", "--per"],
    "qr": [*DQN, "--distributional", "qr", "--atoms", "8", "--n-step", "2"],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ISSUE_21))
def test_pqn_c51_and_qr_killed_after_a_checkpoint_resume_to_the_uninterrupted_run(name, tmp_path):
    args = ISSUE_21[name]
    whole = tmp_path / "whole"
    finish(qlearn(*args, "--out", str(whole)))
    folder = tmp_path / "killed"
    kill_after_first_checkpoint_and_resume(args, folder)
    assert_same_run(folder, whole)
