"""`qlearn.run`: the run folder `qlearn train` writes, resume after an interrupt, the summary's keys."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from qlearn.errors import RunInterrupted
from qlearn.training import TrainConfig, run
from qlearn.training.kinds import kind_of
from qlearn.training.runner import RunSummary

SRC = Path(__file__).resolve().parents[2] / "src"
# FrozenLake, 2 seeds, one block (256 steps) per chunk: several chunks in a second of training.
SMALL = dict(env="FrozenLake-v1", episodes=150, seeds=2, gamma=0.9, epsilon=0.1, eval_episodes=20,
             chunk_steps=256)
# The keys summary.json and `qlearn train --json` have always had (cli._summary before qlearn.run).
SUMMARY_KEYS = ["env", "algo", "seeds", "episodes", "grid_points", "env_steps", "compile_seconds", "train_seconds",
                "steps_per_second", "wall_seconds", "stopped_early", "run_dir", "eval", "optimal", "random", "timings"]
DEEP_SUMMARY_KEYS = ["steps", "preset", "best_eval_return", "solved_step", "solved_seconds"]
# The evaluation report's keys (evaluation.evaluate_states before the EvaluationReport dataclass).
EVAL_KEYS = ["episodes", "mean_return", "success_rate", "mean_length", "mean_penalties", "per_seed_mean_return",
             "per_seed_success_rate", "per_seed_mean_length", "exact_mean_return", "per_seed_exact_mean_return",
             "optimal", "gap_to_optimum", "random", "reward_threshold", "threshold_met", "per_seed_solved",
             "max_abs_dq", "per_seed_max_abs_dq"]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """An uninterrupted run of SMALL, in this process."""
    return run(TrainConfig(**SMALL), out=tmp_path_factory.mktemp("runs") / "whole", progress=False)


def test_summary_keys_are_todays(small_run):
    summary = small_run.summary.to_dict()
    assert list(summary) == SUMMARY_KEYS
    assert list(summary["eval"]) == EVAL_KEYS
    saved = json.loads((small_run.path / "summary.json").read_text())
    # summary.json is written while saving, so its timings stop before the save; the rest is the same
    in_file, final = saved.pop("timings"), summary.pop("timings")
    assert list(in_file) == list(final) and in_file["save"] is None and in_file["total"] is None
    assert in_file["train"] == final["train"] and in_file["evaluate"] == final["evaluate"]
    assert saved == json.loads(json.dumps(summary))
    assert summary["run_dir"] == str(small_run.path) and summary["grid_points"] == 1
    assert summary["env_steps"] == small_run.result.env_steps > 150 * 2  # every episode takes a step or more


def test_a_deep_summary_adds_the_deep_keys_after_eval():
    config = TrainConfig(algo="dqn", steps=1000, preset="cartpole")
    result = SimpleNamespace(best_return=np.array([10.0, 20.0]), solved_step=np.array([-1, 512]),
                             solved_seconds=np.array([np.nan, 3.5]))
    extras = kind_of(config).summary_extras(config, result)
    summary = RunSummary(env="CartPole-v1", algo="dqn", seeds=2, episodes=10, grid_points=1, env_steps=2000,
                         compile_seconds=1.0, train_seconds=2.0, steps_per_second=1000.0, wall_seconds=4.0,
                         stopped_early=False, run_dir="r", eval={"episodes": 0}, optimal=None, random=None,
                         extras=extras).to_dict()
    assert list(summary) == SUMMARY_KEYS[:13] + DEEP_SUMMARY_KEYS + SUMMARY_KEYS[13:-1]  # no timings given: none
    assert summary["solved_step"] == [-1, 512] and summary["solved_seconds"] == [None, 3.5]
    assert summary["best_eval_return"] == [10.0, 20.0] and summary["steps"] == 1000


def test_run_evaluate_is_a_fresh_greedy_evaluation(small_run):
    again = small_run.evaluate(episodes=20, seed=SMALL.get("seed", 0) + 1)
    assert again.to_dict() == small_run.summary.eval.to_dict()  # the same episodes give the same numbers
    other = small_run.evaluate(episodes=7, seed=5)
    assert other["episodes"] == 7 and len(other["per_seed_mean_return"]) == 2


@pytest.mark.slow
def test_run_writes_the_folder_qlearn_train_writes(small_run, tmp_path):
    """The CLI in a subprocess and qlearn.run here: byte-equal metrics.csv and qtable.npy."""
    command = [sys.executable, "-m", "qlearn.cli", "train", "FrozenLake-v1", "--episodes", "150", "--seeds", "2",
               "--eval-episodes", "20", "--out", str(tmp_path / "cli"), "--json"]
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    config = TrainConfig(**{**SMALL, "chunk_steps": TrainConfig().chunk_steps})  # the CLI's chunk length
    # Bit-equal because this process starts XLA as the CLI does (tests/conftest.py imports qlearn
    # first): with another CPU device count a lane's arithmetic, and so its last bits, differ.
    mine = run(config, out=tmp_path / "api", progress=False)
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    cli_record = json.loads((tmp_path / "cli" / "run.json").read_text())
    assert cli_record["config"] == json.loads((mine.path / "run.json").read_text())["config"]
    for name in ("metrics.csv", "qtable.npy"):
        assert (tmp_path / "cli" / name).read_bytes() == (mine.path / name).read_bytes(), name
    assert json.loads(done.stdout)["eval"] == mine.summary.to_dict()["eval"]


def test_resume_after_an_interrupt_reaches_the_uninterrupted_numbers(small_run, tmp_path):
    chunks = []

    def interrupt_after_two(result):
        chunks.append(len(result.chunk_log))
        if len(chunks) == 2:
            raise KeyboardInterrupt  # what the first Ctrl-C does after the running chunk

    path = tmp_path / "interrupted"
    with pytest.raises(RunInterrupted) as raised:
        run(TrainConfig(**SMALL), out=path, progress=False, on_chunk=interrupt_after_two)
    assert raised.value.run_dir == path and f"--resume {path}" in str(raised.value)
    record = json.loads((path / "run.json").read_text())
    assert record["status"] == "running" and len(record["chunks"]) == 2
    assert not (path / "qtable.npy").exists()
    resumed = run(resume=path, progress=False)
    assert resumed.path == path and len(resumed.result.chunk_log) == len(small_run.result.chunk_log)
    for name in ("metrics.csv", "qtable.npy"):
        assert (path / name).read_bytes() == (small_run.path / name).read_bytes(), name
    assert resumed.summary.eval.to_dict() == small_run.summary.eval.to_dict()
    assert json.loads((path / "run.json").read_text())["status"] == "finished"


def test_resume_refuses_a_finished_run_and_new_overrides(small_run):
    from qlearn.errors import QlearnError

    with pytest.raises(QlearnError, match="already finished"):
        run(resume=small_run.path, progress=False)
    with pytest.raises(QlearnError, match="drop episodes"):
        run(resume=small_run.path, progress=False, episodes=5)


def test_an_existing_folder_is_not_overwritten(small_run):
    from qlearn.errors import QlearnError

    before = (small_run.path / "metrics.csv").read_bytes()
    with pytest.raises(QlearnError, match="already exists"):
        run(TrainConfig(**SMALL), out=small_run.path, progress=False)
    assert (small_run.path / "metrics.csv").read_bytes() == before


@pytest.mark.slow
def test_two_root_seeds_of_one_config_have_no_winner(tmp_path):
    """The same config on root seeds 0 and 100 (6 seeds each): noise, not a better config."""
    from qlearn.analysis.compare import compare

    config = TrainConfig(**{**SMALL, "seeds": 6, "episodes": 1000})
    runs = [run(config, out=tmp_path / "seed0", progress=False),
            run(TrainConfig(**{**config.to_dict(), "seed": 100}), out=tmp_path / "seed100", progress=False)]
    per_seed = [r.summary.eval["per_seed_exact_mean_return"] for r in runs]
    assert per_seed[0] != per_seed[1]  # the seeds really trained differently
    comparison = compare([r.path for r in runs])
    assert comparison.winner is None, comparison.reason


def test_the_plain_progress_line_holds_the_mean_of_each_lanes_last_100_returns():
    # Off a terminal each chunk is one line (issue 17, item 6.7); its mean return is hand-checked.
    import types

    from qlearn.training.runner import progress_line

    returns = np.zeros((2, 300, 6), np.float32)
    returns[0, :150, 0] = np.arange(150)  # lane 0: 150 episodes done, the last 100 are 50..149
    returns[1, :20, 0] = -1.0  # lane 1: 20 done
    lanes = types.SimpleNamespace(metrics=returns, episodes_done=np.array([150, 20]))
    result = types.SimpleNamespace(lanes=lanes, chunk_log=[{"episodes_done_min": 20}])
    expected = (np.arange(50, 150).sum() - 20) / 120
    assert progress_line(result, 300, False, 12.34) == \
        f"training: 20/300 episodes, mean return {expected:,.1f} (last 100 episodes, all lanes), 12.3 s"
    nothing_yet = types.SimpleNamespace(lanes=types.SimpleNamespace(metrics=returns, episodes_done=np.array([0, 0])),
                                        chunk_log=[{"episodes_done_min": 0}])
    assert progress_line(nothing_yet, 300, False, 1.0) == "training: 0/300 episodes, 1.0 s"
