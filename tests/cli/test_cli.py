"""The `qlearn` command end to end, in subprocesses, with every bad input the issue lists."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

QLEARN = [sys.executable, "-m", "qlearn.cli"]


def run(*args, cwd, timeout=240):
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "COLUMNS": "120"}
    return subprocess.run([*QLEARN, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def run_json(*args, cwd):
    done = run(*args, "--json", cwd=cwd)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def assert_refused(done, *phrases):
    """Exit status 2, one sentence on stderr naming the problem, and no traceback."""
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout
    for phrase in phrases:
        assert phrase.lower() in done.stderr.lower(), done.stderr


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def quickstart(workdir):
    return run_json("quickstart", "--out", workdir / "qs", cwd=workdir)


def test_quickstart_reaches_the_optimum_and_reports_all_three(quickstart, workdir):
    summary = quickstart
    for key in ("env", "algo", "seeds", "episodes", "env_steps", "compile_seconds", "train_seconds",
                "steps_per_second", "run_dir", "eval", "optimal", "random", "wall_seconds"):
        assert key in summary
    assert summary["env"] == "Taxi-v4" and summary["seeds"] == 4
    assert summary["optimal"]["mean_return"] == pytest.approx(7.93, abs=1e-6)
    assert summary["random"]["mean_return"] == pytest.approx(-771.09, abs=0.01)
    assert all(abs(r - 7.93) < 0.05 for r in summary["eval"]["per_seed_exact_mean_return"])
    assert len(summary["eval"]["per_seed_mean_return"]) == 4
    assert summary["steps_per_second"] == pytest.approx(summary["env_steps"] / summary["train_seconds"])
    # The whole command's clock holds its training (speed itself is benchmarks/overhead.py's to show:
    # a time limit here failed whenever the machine was busy).
    assert summary["wall_seconds"] >= summary["train_seconds"] > 0


def test_quickstart_table_names_random_trained_and_optimum(workdir):
    done = run("quickstart", "--out", workdir / "qs-table", cwd=workdir)
    assert done.returncode == 0, done.stderr
    for phrase in ("random policy", "trained q-learning", "optimum", "reward_threshold", "Try next"):
        assert phrase in done.stdout


def test_run_folder_holds_the_documented_files(quickstart):
    run_dir = Path(quickstart["run_dir"])
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "finished" and record["config"]["env"] == "Taxi-v4"
    assert {"jax", "gymnasium", "qlearn"} <= set(record["versions"])
    metrics = pd.read_csv(run_dir / "metrics.csv")
    assert {"seed", "episode", "return", "length", "terminated", "truncated"} <= set(metrics.columns)
    assert metrics.groupby("seed").size().tolist() == [10_000] * 4
    qtable = np.load(run_dir / "qtable.npy")
    assert qtable.shape == (4, 500, 6)
    assert json.loads((run_dir / "summary.json").read_text())["eval"]["episodes"] == 1000


def test_train_json_and_a_grid(workdir):
    summary = run_json("train", "FrozenLake-v1", "--episodes", "3000", "--seeds", "2", "--gamma", "0.9,0.99",
                       "--eval-episodes", "200", "--env-arg", "is_slippery=false", "--out", workdir / "fl", cwd=workdir)
    assert summary["grid_points"] == 2 and len(summary["eval"]["per_seed_mean_return"]) == 4
    assert summary["optimal"]["mean_return"] == pytest.approx(1.0)
    metrics = pd.read_csv(workdir / "fl" / "metrics.csv")
    assert set(metrics["gamma"]) == {0.9, 0.99}


def test_eval_optimal_runs_and_watch(quickstart, workdir):
    run_dir = quickstart["run_dir"]
    evaluation = run_json("eval", run_dir, "--episodes", "100", cwd=workdir)
    assert evaluation["eval"]["episodes"] == 100
    assert evaluation["eval"]["mean_return"] == pytest.approx(7.93, abs=1.0)
    best = run_json("optimal", "FrozenLake8x8-v1", cwd=workdir)
    assert {"env", "gamma", "mean_return", "mean_length", "horizon_optimum"} <= set(best)
    assert best["mean_return"] == pytest.approx(0.863, abs=5e-4)
    assert best["horizon_optimum"] == pytest.approx(0.913, abs=5e-4)
    listed = run_json("runs", cwd=workdir / "..")  # a root without runs/
    assert listed == []
    listed = run_json("runs", "--root", workdir, cwd=workdir)
    assert any(row["run_dir"] == run_dir for row in listed)
    played = run_json("watch", run_dir, "--episodes", "2", cwd=workdir)
    assert [e["terminated"] for e in played["episodes"]] == [True, True]
    assert all(e["return"] > 0 for e in played["episodes"])
    terminal = run("watch", run_dir, "--delay", "0", cwd=workdir)
    assert terminal.returncode == 0 and "R" in terminal.stdout and "step 1" in terminal.stdout


def test_watch_writes_a_gif(quickstart, workdir):
    gif = workdir / "taxi.gif"
    done = run("watch", quickstart["run_dir"], "--gif", gif, cwd=workdir)
    assert done.returncode == 0, done.stderr
    from PIL import Image

    with Image.open(gif) as image:
        assert image.n_frames > 5


def test_bad_input_gets_one_sentence_and_exit_2(workdir, quickstart):
    assert_refused(run("train", "Taxy-v3", cwd=workdir), "Taxi-v4")
    for flag, value in (("--alpha", "1.5"), ("--gamma", "-0.1"), ("--epsilon", "2")):
        assert_refused(run("train", "Taxi-v4", flag, value, cwd=workdir), flag.strip("-"), "between 0 and 1")
    assert_refused(run("train", "Taxi-v4", "--episodes", "0", cwd=workdir), "episodes")
    assert_refused(run("train", "CartPole-v1", cwd=workdir), "continuous", "discretize")
    assert_refused(run("train", "Taxi-v4", "--out", quickstart["run_dir"], cwd=workdir), "already exists", "--overwrite")
    assert_refused(run("train", "Taxi-v4", "--env-arg", "is_rainy=maybe", cwd=workdir), "is_rainy")
    assert_refused(run("train", "Taxi-v4", "--env-arg", "colour=red", cwd=workdir), "colour")
    foreign = workdir / "foreign"
    foreign.mkdir(exist_ok=True)
    (foreign / "notes.txt").write_text("not a run")
    assert_refused(run("eval", foreign, cwd=workdir), "not a qlearn run folder")
    assert_refused(run("watch", foreign, cwd=workdir), "not a qlearn run folder")
    corrupt = workdir / "corrupt"
    corrupt.mkdir(exist_ok=True)
    (corrupt / "run.json").write_text("{not json")
    assert_refused(run("eval", corrupt, cwd=workdir), "not valid json", "damaged")
    assert_refused(run("eval", workdir / "missing", cwd=workdir), "not a folder")


def test_existing_run_is_kept_unless_overwrite(workdir):
    out = workdir / "keep"
    first = run_json("train", "CliffWalking-v1", "--episodes", "50", "--seeds", "1", "--eval-episodes", "10",
                     "--out", out, cwd=workdir)
    before = (out / "metrics.csv").read_bytes()
    assert run("train", "CliffWalking-v1", "--episodes", "60", "--out", out, cwd=workdir).returncode == 2
    assert (out / "metrics.csv").read_bytes() == before
    second = run_json("train", "CliffWalking-v1", "--episodes", "60", "--seeds", "1", "--eval-episodes", "10",
                      "--out", out, "--overwrite", cwd=workdir)
    assert first["episodes"] == 50 and second["episodes"] == 60
    assert len(pd.read_csv(out / "metrics.csv")) == 60


def test_ctrl_c_keeps_finished_chunks_and_resume_gives_the_uninterrupted_result(workdir):
    args = ["train", "Taxi-v4", "--episodes", "200000", "--seeds", "2", "--eval-episodes", "10"]
    straight = run_json(*args, "--out", workdir / "straight", cwd=workdir)
    out = workdir / "interrupted"
    env = {**os.environ, "COLUMNS": "120"}
    # A shell's background jobs inherit SIGINT as ignored, and Python then never raises
    # KeyboardInterrupt: give the child the default handler, as a terminal would.
    process = subprocess.Popen([*QLEARN, *args, "--out", str(out)], cwd=workdir, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while not (out / "checkpoint.npz").exists() and time.time() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    record = json.loads((out / "run.json").read_text())
    if process.returncode == 0:  # training finished before the signal landed: nothing to resume
        pytest.skip("training finished before Ctrl-C arrived; the machine was faster than this test expects")
    assert process.returncode == 130, stderr
    assert "--resume" in stderr and record["status"] == "running"
    assert min(record["episodes_done"]) < 200_000
    resumed = run_json("train", "Taxi-v4", "--resume", out, cwd=workdir)
    assert resumed["run_dir"] == str(out)
    a = pd.read_csv(workdir / "straight" / "metrics.csv")
    b = pd.read_csv(out / "metrics.csv")
    pd.testing.assert_frame_equal(a, b)
    assert np.array_equal(np.load(workdir / "straight" / "qtable.npy"), np.load(out / "qtable.npy"))
    assert straight["env_steps"] == resumed["env_steps"]


def test_help_explains_options_with_defaults(workdir):
    done = run("train", "--help", cwd=workdir)
    assert done.returncode == 0
    for phrase in ("--episodes", "10000", "--env-arg", "--resume", "--overwrite", "--json"):
        assert phrase in done.stdout
