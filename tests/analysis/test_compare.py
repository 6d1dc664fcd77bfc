"""`qlearn compare`: the table, the winner rule, and every bad input, on real and hand-made run folders."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from qlearn.analysis.compare import compare, solved_fraction
from qlearn.errors import QlearnError

QLEARN = [sys.executable, "-m", "qlearn.cli"]


def cli(*args, cwd=None):
    env = {**os.environ, "COLUMNS": "160"}
    return subprocess.run([*QLEARN, *map(str, args)], capture_output=True, text=True, timeout=240, env=env, cwd=cwd)


def assert_refused(done, *phrases):
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout
    for phrase in phrases:
        assert phrase.lower() in done.stderr.lower(), done.stderr


def fake_run(path: Path, returns, env_id="Taxi-v4", optimum=7.93, random=-771.09, threshold=8.0, points=None) -> Path:
    """A minimal run folder (run.json + summary.json) with given per-seed exact returns."""
    path.mkdir(parents=True)
    points = points or [{"alpha": 0.1}]
    seeds = len(returns) // len(points)
    record = {"kind": "qlearn-run", "format": 1, "config": {"env": env_id, "algo": "q-learning", "seeds": seeds,
                                                          "episodes": 100}, "points": points,
              "env_spec": {"id": env_id, "kwargs": {}}}
    (path / "run.json").write_text(json.dumps(record))
    evaluation = {"per_seed_exact_mean_return": list(returns), "per_seed_mean_return": list(returns),
                  "per_seed_success_rate": [1.0] * len(returns), "per_seed_mean_length": [13.0] * len(returns),
                  "optimal": {"horizon_optimum": optimum, "mean_return": optimum, "success_rate": 1.0,
                              "mean_length": 13.07},
                  "random": {"mean_return": random, "success_rate": 0.05}, "reward_threshold": threshold}
    (path / "summary.json").write_text(json.dumps({"eval": evaluation}))
    return path


# -- the rule on hand-made folders (no training) -------------------------------------------------------------
def test_no_winner_when_noisy_intervals_overlap(tmp_path):
    a = fake_run(tmp_path / "a", [-29.0, -27.7, -22.9, -40.3])
    b = fake_run(tmp_path / "b", [-33.8, -26.3, -18.1, -29.8])
    result = compare([a, b])
    assert result.winner is None
    p = result.improvement[(str(a), str(b))]
    assert p.value == pytest.approx(7 / 16) and p.low < 0.5 < p.high
    assert result.entries[0].iqm.overlaps(result.entries[1].iqm)


def test_winner_when_every_seed_is_better(tmp_path):
    a = fake_run(tmp_path / "a", [-5.0, -4.0, -6.0, -5.5, -4.5])
    b = fake_run(tmp_path / "b", [-50.0, -40.0, -60.0, -55.0, -45.0])
    c = fake_run(tmp_path / "c", [-30.0, -20.0, -25.0, -35.0, -28.0])
    result = compare([b, a, c])
    assert result.winner == str(a)
    assert result.improvement[(str(a), str(b))].ci == [1.0, 1.0]


def test_length_is_better_when_shorter(tmp_path):
    a, b = fake_run(tmp_path / "a", [1.0] * 4), fake_run(tmp_path / "b", [1.0] * 4)
    for path, length in ((a, 20.0), (b, 13.0)):
        summary = json.loads((path / "summary.json").read_text())
        summary["eval"]["per_seed_mean_length"] = [length + i * 0.1 for i in range(4)]
        (path / "summary.json").write_text(json.dumps(summary))
    assert compare([a, b], metric="length").winner == str(b)


def test_grid_points_are_compared_separately(tmp_path):
    grid = fake_run(tmp_path / "g", [1.0, 1.1, 1.2, -9.0, -9.1, -9.2], points=[{"alpha": 0.5}, {"alpha": 0.1}])
    result = compare([grid])
    assert [e.label for e in result.entries] == [f"{grid}#0", f"{grid}#1"]
    assert result.winner == f"{grid}#0"


def test_solved_caps_an_unreachable_threshold_at_the_optimum():
    taxi = {"reward_threshold": 8.0, "optimal": {"horizon_optimum": 7.93}}
    assert solved_fraction(__import__("numpy").array([7.93, 7.93, 7.5, 7.93]), taxi) == 0.75
    assert solved_fraction(__import__("numpy").array([0.0]), {"reward_threshold": None, "optimal": None}) is None


def test_bad_folders_are_one_sentence(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(QlearnError, match="no run.json"):
        compare([tmp_path / "empty"])
    broken = fake_run(tmp_path / "broken", [1.0, 2.0])
    (broken / "summary.json").write_text("{not json")
    with pytest.raises(QlearnError, match="unreadable"):
        compare([broken])
    (broken / "summary.json").unlink()
    with pytest.raises(QlearnError, match="no summary.json"):
        compare([broken])
    with pytest.raises(QlearnError, match="Unknown metric"):
        compare([tmp_path / "empty"], metric="reward")


def test_different_envs_are_refused_unless_normalised(tmp_path):
    taxi = fake_run(tmp_path / "taxi", [7.9, 7.93, 7.5, 7.0])
    lake = fake_run(tmp_path / "lake", [0.5, 0.6, 0.7, 0.74], env_id="FrozenLake-v1", optimum=0.74, random=0.014,
                    threshold=0.7)
    with pytest.raises(QlearnError, match="different environments.*--normalise"):
        compare([taxi, lake])
    result = compare([taxi, lake], normalise=True)
    assert result.entries[1].scores.max() == pytest.approx(1.0)
    assert all(0.0 <= e.scores.min() and e.scores.max() <= 1.0 + 1e-9 for e in result.entries)
    with pytest.raises(QlearnError, match="--normalise works for"):
        compare([taxi, lake], metric="length", normalise=True)


# -- the command on real runs ------------------------------------------------------------------------------
def test_cli_names_the_clearly_better_run(trained):
    done = cli("compare", trained("taxi_200"), trained("taxi_10k"), "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["winner"] == str(trained("taxi_10k"))
    assert data["unit"] == "seed"
    for run in data["runs"]:
        assert {"run_dir", "iqm", "ci", "mean"} <= set(run)
        assert run["ci"][0] <= run["iqm"] <= run["ci"][1]
    strong = next(r for r in data["runs"] if r["run_dir"] == str(trained("taxi_10k")))
    assert strong["iqm"] == pytest.approx(7.93, abs=1e-6) and strong["solved_fraction"] == 1.0
    assert strong["distance_to_optimum"] == pytest.approx(0.0, abs=1e-6)


def test_cli_refuses_a_winner_between_two_seedings_of_one_config(trained):
    done = cli("compare", trained("taxi_10k"), trained("taxi_10k_seed100"))
    assert done.returncode == 0, done.stderr
    assert "No winner" in done.stdout and "IQM" in done.stdout
    data = json.loads(cli("compare", trained("taxi_10k"), trained("taxi_10k_seed100"), "--json").stdout)
    assert data["winner"] is None
    assert data["probability_of_improvement"][0]["ci"][0] <= 0.5 <= data["probability_of_improvement"][0]["ci"][1]


def test_cli_refuses_mixed_envs_and_empty_folders(trained, tmp_path):
    assert_refused(cli("compare", trained("taxi_200"), trained("cliff_q")), "different environments", "--normalise")
    (tmp_path / "empty").mkdir()
    assert_refused(cli("compare", tmp_path / "empty", trained("taxi_200")), "no run.json")
    assert_refused(cli("compare", tmp_path / "missing"), "is not a folder")


def test_a_non_finite_exact_return_is_one_sentence(tmp_path):
    """A greedy policy that loops forever without a time limit has exact return -inf: `qlearn compare`
    says so in one sentence with the fix, instead of a ValueError traceback from the statistics."""
    a = fake_run(tmp_path / "a", [-13.0, -13.0, float("-inf")], env_id="CliffWalking-v1")
    b = fake_run(tmp_path / "b", [-13.0, -15.0, -13.0], env_id="CliffWalking-v1")
    with pytest.raises(QlearnError, match="not finite"):
        compare([a, b])
    assert_refused(cli("compare", a, b), "not finite", "max_episode_steps")
