"""The benchmarks run with `--quick` and print sane numbers.

The benchmarks run under this interpreter, or under `$QLEARN_BENCH_PYTHON` when set (one with the
peers installed, e.g. `QLEARN_BENCH_PYTHON=/work/venv-bench/bin/python`), so that the peers' code
paths run too; without the peers those tests check that they are skipped cleanly.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
PYTHON = os.environ.get("QLEARN_BENCH_PYTHON") or sys.executable


def importable(*modules: str) -> bool:
    """Whether the benchmarks' interpreter can import every one of `modules`."""
    check = f"import importlib.util, sys; sys.exit(any(importlib.util.find_spec(m) is None for m in {modules!r}))"
    return subprocess.run([PYTHON, "-c", check], capture_output=True).returncode == 0


def run_benchmark(name: str, *args: str) -> subprocess.CompletedProcess:
    """Run `benchmarks/<name>` in a fresh process with qlearn from source."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    env.pop("XLA_FLAGS", None)  # let the benchmark's qlearn import pick the device count itself
    return subprocess.run([PYTHON, str(BENCHMARKS / name), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def test_dqn_cartpole_quick():
    done = run_benchmark("dqn_cartpole.py", "--quick", "--skip-sb3", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout)
    assert r["size"] == "quick" and r["early_stop"] is True
    assert r["sb3"] is None and r["sb3_skipped"] == "--skip-sb3"
    assert r["ratio_time_to_solve_sb3_over_qlearn"] is None
    q = r["qlearn"]
    assert q["env"] == "CartPole-v1" and q["preset"] == "cartpole" and q["seeds"] == 2
    assert q["steps_budget"] == 3000 and 0 < q["env_steps"] <= 2 * 3000
    assert q["wall_seconds"] >= q["compile_seconds"] > 0 and q["train_seconds"] > 0
    assert len(q["per_seed_solved"]) == len(q["per_seed_best_return"]) == len(q["per_seed_fresh_return"]) == 2
    assert 0.0 <= q["solved_fraction"] <= 1.0
    assert all(9 <= x <= 500 for x in q["per_seed_best_return"])  # CartPole returns: 8..500
    assert q["eval_log"] and all(len(e["mean_return"]) == 2 for e in q["eval_log"])
    speed = r["speed"]
    assert speed["1_seed"]["seeds"] == 1 and speed["8_seeds"]["seeds"] == 8
    assert speed["8_seeds"]["env_steps"] == 8 * speed["8_seeds"]["steps_per_seed"]
    assert speed["ratio_8_vs_1"] > 0 and isinstance(speed["pass"], bool)
    assert "others" not in r


def test_dqn_cartpole_needs_sb3_or_skip(monkeypatch):
    """Without SB3 and without --skip-sb3 the full benchmark says so in one sentence and exits 2."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import dqn_cartpole
    finally:
        sys.path.remove(str(BENCHMARKS))
    monkeypatch.setattr(dqn_cartpole, "sb3_available", lambda: False)
    assert dqn_cartpole.main([]) == 2


def test_overhead_quick():
    """The overhead benchmark runs a job cold then warm in fresh processes and reads their compiling;
    beside it MABWiser does the same bandit work (on half the runs, scaled), or is skipped in one line."""
    done = run_benchmark("overhead.py", "--jobs", "bandit", "--quick", "--json", "--peers", "mabwiser",
                         "--mabwiser-fraction", "0.5")
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout)
    assert r["quick"] is True and r["repeats"] == 1 and "help" not in r
    assert len(r["load_average_start"]) == len(r["load_average_end"]) == 3
    cold, warm = r["jobs"]["bandit"]["cold"], r["jobs"]["bandit"]["warm"]
    assert cold["cache_hits"] == 0 and cold["cache_misses"] > 0
    assert warm["cache_hits"] == cold["cache_misses"] and warm["cache_misses"] == 0
    assert 0 < warm["compile"] < cold["compile"] and r["jobs"]["bandit"]["warm_over_cold_compile"] < 1
    for run in (cold, warm):
        assert run["wall"] > run["train"] > 0 and 0 < run["overhead_share"] < 1
        assert run["wall"] > run["wall_seconds"] > run["train"]  # the command's wall leaves out start-up
    peer = r["peers"]["mabwiser"]
    if not importable("mabwiser"):
        assert peer == {"skipped": "mabwiser is not installed"}
        assert "mabwiser is not installed: skipping the mabwiser comparison" in done.stderr
        return
    # 20 runs x 200 steps: 10 runs timed (fraction 0.5) and 5 (the linearity check), scaled to 20.
    assert (peer["runs"], peer["horizon"], peer["arms"], peer["batch"]) == (20, 200, 10, 200)
    assert sorted(peer["measured_seconds"]) == ["10", "5"] and peer["scaled"] is True
    assert abs(peer["seconds"] - 2 * peer["measured_seconds"]["10"]) < 1e-9
    assert peer["linearity"] > 0
    for state, run in (("cold", cold), ("warm", warm)):
        assert abs(peer["ratios"][state]["ratio"] - peer["seconds"] / run["wall_seconds"]) < 1e-9
    assert peer["ratios"]["cold"]["target"] == 5 and peer["ratios"]["warm"]["target"] == 8


@pytest.mark.slow
def test_overhead_quick_dqn_against_sb3():
    """The dqn job cold and warm, and SB3's DQN as its own process beside it, each with its greedy return."""
    done = run_benchmark("overhead.py", "--jobs", "dqn", "--quick", "--json", "--peers", "sb3")
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout)
    cold, warm = r["jobs"]["dqn"]["cold"], r["jobs"]["dqn"]["warm"]
    for run in (cold, warm):
        assert 8 <= run["greedy_return"] <= 500 and run["greedy_episodes"] > 0  # CartPole returns: 8..500
    peer = r["peers"]["sb3"]
    if not importable("torch", "stable_baselines3"):
        assert peer == {"skipped": "stable-baselines3 or torch is not installed"}
        assert "torch is not installed: skipping the sb3 comparison" in done.stderr
        return
    assert peer["seeds"] == len(peer["runs"]) == 1
    run = peer["runs"][0]
    assert run["seed"] == 0 and run["wall"] == peer["wall"]
    assert run["steps_budget"] == 3000 and 3000 <= run["env_steps"] < 3000 + 256  # SB3 trains every 256 steps
    assert 8 <= run["greedy_return"] <= 500 and run["greedy_episodes"] == 10 and run["torch_threads"] == 1
    assert run["wall"] > run["eval_seconds"] > 0
    for state, run in (("cold", cold), ("warm", warm)):
        assert abs(peer["ratios"][state]["ratio"] - peer["wall"] / run["wall"]) < 1e-9
    assert peer["ratios"]["cold"]["target"] == 10 and peer["ratios"]["warm"]["target"] == 15


def test_overhead_linear_estimate_by_hand():
    """MABWiser's seconds for all runs come from the most runs timed; linearity compares per-run seconds."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import overhead_peers
    finally:
        sys.path.remove(str(BENCHMARKS))
    # 200 runs in 50 s (0.25 s a run), 100 runs in 20 s (0.2 s a run): 1000 runs ~ 250 s, linearity 1.25.
    estimate = overhead_peers.linear_estimate({100: 20.0, 200: 50.0}, 1000)
    assert estimate == {"seconds": 250.0, "scaled": True, "linearity": 1.25}
    assert overhead_peers.linear_estimate({1000: 80.0}, 1000) == {"seconds": 80.0, "scaled": False, "linearity": None}
    assert overhead_peers.measured_run_counts(1000, 0.2) == [100, 200]
    assert overhead_peers.measured_run_counts(1000, 1.0) == [1000]
    assert overhead_peers.measured_run_counts(3, 0.1) == [1]  # never fewer than one run


def test_overhead_rejects_unknown_jobs():
    done = run_benchmark("overhead.py", "--jobs", "bandit,nope")
    assert done.returncode == 2 and "unknown jobs ['nope']" in done.stderr


def test_overhead_rejects_unknown_peers_and_fractions():
    done = run_benchmark("overhead.py", "--jobs", "bandit", "--peers", "sb3,nope")
    assert done.returncode == 2 and "unknown peers ['nope']" in done.stderr
    done = run_benchmark("overhead.py", "--jobs", "bandit", "--mabwiser-fraction", "0")
    assert done.returncode == 2 and "--mabwiser-fraction 0.0 outside (0, 1]" in done.stderr
    done = run_benchmark("overhead.py", "--jobs", "dqn", "--sb3-seeds", "0")
    assert done.returncode == 2 and "--sb3-seeds 0 < 1" in done.stderr


@pytest.mark.slow
def test_own_table_speed_quick():
    """The P-table benchmark compiles FrozenLake's own table, runs the host loop beside it, reports the optimum."""
    done = run_benchmark("own_table_speed.py", "--quick", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout)
    assert r["seeds"] == 4 and r["episodes"] == 100 and r["ratio"] > 0 and isinstance(r["pass"], bool)
    for side in ("compiled", "host"):
        assert r[side]["env_steps"] > 4 * 100 and r[side]["seconds"] > 0
    assert 0 < r["optimum_mean_return"] <= 1 and 0 < r["optimum_success_rate"] <= 1


@pytest.mark.slow
def test_algorithmic_tabular_quick():
    """The algorithmic-tasks table runs Copy with and without a history and reports each row."""
    done = run_benchmark("algorithmic_tabular.py", "--quick", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    rows = json.loads(done.stdout)["rows"]
    assert [(row["task"], row["k"], row["n_states"]) for row in rows] == [("Copy-v0", 0, 6), ("Copy-v0", 1, 126)]
    assert all(0 <= row["seeds_solved"] <= 4 and row["median_min_length"] >= 2 for row in rows)


@pytest.mark.slow
def test_minatar_breakout_quick():
    done = run_benchmark("minatar_breakout.py", "--quick", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout)
    assert r["steps"] == 3000 and r["wall"] > 0 and len(r["per_seed"]) == 1
    assert 0 <= r["random"] < 2 and r["ratio"] == pytest.approx(r["greedy"] / r["random"])
@pytest.mark.skipif(not importable("ale_py", "cv2"), reason="needs qlearn[atari]")
def test_atari_smoke_quick():
    done = run_benchmark("atari_smoke.py", "--quick", "--skip-sb3", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout)
    assert out["qlearn"]["network"] == "NatureCNN" and out["qlearn"]["updates"] == 51  # steps 1000, 1004, ..., 1200
    assert out["qlearn"]["learn_seconds"] > 0
