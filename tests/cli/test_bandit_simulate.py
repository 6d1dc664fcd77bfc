"""`qlearn bandit simulate` in subprocesses: --json keys, the plot, bad inputs; and the ch07 example."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qlearn.cli.bandit import DEFAULT_ARMS, simulate_strategies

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
    (("--arms", "0.1,0.2", "--testbed", "sutton-barto"), "not both"),
    # The issue: without --arms a bad horizon was answered "give either --arms ... or --testbed".
    (("--horizon", -5), "--horizon (steps per run) must be a whole number"),
    (("--horizon", 0), "--horizon (steps per run) must be a whole number"),
    (("--runs", -1), "--runs must be a whole number"),
    (("--testbed", "sutton-barto", "--runs", 0), "--runs must be a whole number"),
])
def test_bad_input_is_one_sentence(tmp_path, args, phrase):
    done = run(*args, cwd=tmp_path)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout
    assert phrase.lower() in done.stderr.lower(), done.stderr


def test_no_problem_given_runs_the_default_one_and_says_so(tmp_path):
    done = run("--strategies", "ucb1", "--horizon", 50, "--runs", 4, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"No --arms or --testbed given: five ads with click rates {DEFAULT_ARMS}" in done.stdout
    assert json.loads(run("--strategies", "ucb1", "--horizon", 50, "--runs", 4, "--json",
                          cwd=tmp_path).stdout)["default_problem"] is True


def test_strategies_in_one_table_face_the_same_testbeds_run_by_run():
    # The issue: each strategy drew its own testbeds (fold_in per strategy), so Thompson could
    # show a lower regret and a lower mean reward than UCB1 at once: it faced other problems.
    import jax

    from qlearn.bandits import arms, strategies

    chosen = {"thompson": strategies.thompson_gaussian(), "ucb1": strategies.parse("ucb1")}
    results = simulate_strategies(arms.sutton_barto(10), chosen, 20, 8, jax.random.key(5), quiet=True)
    drawn = {spec: result.arm_means for spec, result in results.items()}
    assert drawn["thompson"].shape == (8, 10)
    np.testing.assert_array_equal(drawn["thompson"], drawn["ucb1"])
    assert len({tuple(row) for row in drawn["ucb1"]}) == 8  # every run its own problem


def test_a_strategy_compared_with_itself_gives_the_same_numbers(tmp_path):
    done = run("--testbed", "sutton-barto", "--strategies", "thompson,ts", "--horizon", 100, "--runs", 8, "--json",
               cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)["strategies"]
    for key in ("regret", "regret_ci", "mean_reward", "clicks_lost", "optimal_action_rate_last100"):
        assert rows["thompson"][key] == rows["ts"][key], key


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


def test_the_table_fits_80_columns_without_cutting_a_cell(tmp_path):
    env = {**os.environ, "COLUMNS": "80", "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run([sys.executable, "-m", "qlearn.cli", "bandit", "simulate", "--horizon", "300", "--runs", "4"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=240, env=env)
    assert done.returncode == 0, done.stderr
    table = done.stdout
    assert "…" not in table and max(map(len, table.splitlines())) <= 80, table
    strategies = {"thompson", "ucb1", "epsilon-greedy"}
    rows = {words[0]: words for words in map(str.split, table.splitlines()) if words and words[0] in strategies}
    assert set(rows) == strategies and all(len(row) == 8 for row in rows.values())
