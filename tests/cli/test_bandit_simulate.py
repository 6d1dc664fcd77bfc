"""`qlearn bandit simulate` in subprocesses: --json keys, the plot, bad inputs; and the ch07 example."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(*args, cwd, timeout=240):
    env = {**os.environ, "COLUMNS": "120"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "qlearn.cli", "bandit", "simulate", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_json_keys_and_plot(tmp_path):
    plot = tmp_path / "regret.png"
    done = run("--arms", "0.10,0.11,0.12,0.09,0.105", "--strategies", "thompson,ucb1,epsilon-greedy:0.1",
               "--horizon", 500, "--runs", 20, "--seed", 3, "--plot", plot, "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    for key in ("horizon", "runs", "wall_seconds", "lai_robbins_bound", "strategies"):
        assert key in summary
    assert summary["horizon"] == 500 and summary["runs"] == 20 and summary["lai_robbins_bound"] > 0
    assert set(summary["strategies"]) == {"thompson", "ucb1", "epsilon-greedy:0.1"}
    for row in summary["strategies"].values():
        for key in ("regret", "regret_ci", "mean_reward", "mean_reward_last100", "optimal_action_rate_last100"):
            assert key in row
        low, high = row["regret_ci"]
        assert low <= row["regret"] <= high
    assert plot.stat().st_size > 1000


def test_testbed_has_no_bound(tmp_path):
    done = run("--testbed", "sutton-barto", "--strategies", "thompson,ucb:2", "--horizon", 50, "--runs", 4, "--json",
               cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["lai_robbins_bound"] is None


@pytest.mark.parametrize("args, phrase", [
    (("--arms", "0.1,1.5"), "outside [0, 1]"),
    (("--arms", "0.1,-0.1"), "outside [0, 1]"),
    (("--arms", "0.1,0.2", "--horizon", 0), "horizon"),
    (("--arms", "0.1,0.2", "--runs", 0), "runs"),
    (("--arms", "0.1,0.2", "--strategies", "thomson"), "known strategies"),
    (("--arms", "0.1,abc"), "not a comma-separated"),
    ((), "--arms"),
])
def test_bad_input_is_one_sentence(tmp_path, args, phrase):
    done = run(*args, cwd=tmp_path)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout
    assert phrase.lower() in done.stderr.lower(), done.stderr


def test_ch07_example_quick(tmp_path):
    env = {**os.environ}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    env.pop("XLA_FLAGS", None)
    plot = tmp_path / "ch07.png"
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "ch07_ad_clicks.py"), "--quick", "--plot", str(plot)],
                          capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for name in ("random", "epsilon-greedy:0.1", "ucb1", "thompson"):
        assert name in done.stdout
    assert plot.exists()
