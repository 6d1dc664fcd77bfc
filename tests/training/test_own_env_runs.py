"""A user's own env named `module:EnvId` through train, the run folder's record, resume, load and
the CLI (tests/envs/own_envs.py registers WindyGridworld-v0 when imported)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import qlearn
from qlearn.errors import RunInterrupted
from qlearn.training import TrainConfig

ENVS_DIR = Path(__file__).resolve().parents[1] / "envs"
WINDY = "own_envs:WindyGridworld-v0"
CONFIG = dict(env=WINDY, episodes=120, seeds=2, alpha=0.5, gamma=1.0, epsilon=0.1, eval_episodes=10, chunk_steps=512)


@pytest.fixture(autouse=True)
def own_envs_importable(monkeypatch):
    monkeypatch.syspath_prepend(str(ENVS_DIR))


def test_module_id_trains_natively_resumes_and_loads(tmp_path):
    chunks = []

    def interrupt_after_one(result):
        chunks.append(len(result.chunk_log))
        if len(chunks) == 1:
            raise KeyboardInterrupt

    path = tmp_path / "windy"
    with pytest.raises(RunInterrupted):
        qlearn.run(TrainConfig(**CONFIG), out=path, progress=False, on_chunk=interrupt_after_one)
    record = json.loads((path / "run.json").read_text())
    assert record["config"]["env"] == WINDY and record["status"] == "running"
    resumed = qlearn.run(resume=path, progress=False)
    whole = qlearn.run(TrainConfig(**CONFIG), out=tmp_path / "whole", progress=False)
    assert (path / "qtable.npy").read_bytes() == (tmp_path / "whole" / "qtable.npy").read_bytes()
    summary = resumed.summary.to_dict()
    assert summary["optimal"]["mean_return"] == pytest.approx(-15.0)
    assert whole.summary.to_dict()["eval"] == summary["eval"]
    loaded = qlearn.load(path)
    assert loaded.config.env == WINDY and isinstance(loaded.act(30), int)


def test_the_cli_trains_a_module_id_and_refuses_a_bad_one(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ENVS_DIR), os.environ.get("PYTHONPATH", "")]), "COLUMNS": "120"}
    command = [sys.executable, "-m", "qlearn.cli", "train"]
    done = subprocess.run([*command, WINDY, "--episodes", "60", "--seeds", "1", "--out", str(tmp_path / "cli"), "--json"],
                          capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["env"] == WINDY and summary["optimal"]["mean_return"] == pytest.approx(-15.0)
    refused = subprocess.run([*command, "own_envs:NoSuchEnv-v0", "--episodes", "5"], capture_output=True, text=True,
                             env=env, timeout=300, cwd=tmp_path)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert "registers no env 'NoSuchEnv-v0'" in refused.stderr


@pytest.mark.slow
def test_watch_plays_an_algorithmic_run_with_gyms_tape(tmp_path):
    from qlearn.watch import play

    qlearn.run(TrainConfig(env="Copy-v0", episodes=20, seeds=1, eval_episodes=5), out=tmp_path / "copy", progress=False)
    frames = []
    summary = play(tmp_path / "copy", delay=0, show=frames.append)
    assert any("Observation Tape    : " in frame for frame in frames) and len(summary["episodes"]) == 1


@pytest.mark.slow
def test_an_algorithmic_run_resumes_to_the_uninterrupted_numbers(tmp_path):
    """The curriculum lives in the env state, so the checkpoint carries it."""
    config = dict(env="Copy-v0", episodes=300, seeds=2, eval_episodes=5, chunk_steps=256, alpha=0.05, gamma=0.5,
                  initial_q=1.0, epsilon=0.1, epsilon_decay=0.99)
    calls = []

    def interrupt_after_one(result):
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted):
        qlearn.run(TrainConfig(**config), out=tmp_path / "cut", progress=False, on_chunk=interrupt_after_one)
    resumed = qlearn.run(resume=tmp_path / "cut", progress=False)
    whole = qlearn.run(TrainConfig(**config), out=tmp_path / "whole", progress=False)
    for name in ("metrics.csv", "qtable.npy"):
        assert (tmp_path / "cut" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
    assert resumed.summary.to_dict()["eval"] == whole.summary.to_dict()["eval"]
