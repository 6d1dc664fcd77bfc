"""The benchmarks run with `--quick` and print sane numbers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"


def run_benchmark(name: str, *args: str) -> subprocess.CompletedProcess:
    """Run `benchmarks/<name>` in a fresh process with qlearn from source."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    env.pop("XLA_FLAGS", None)  # let the benchmark's qlearn import pick the device count itself
    return subprocess.run([sys.executable, str(BENCHMARKS / name), *args], cwd=ROOT, env=env,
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
    """The overhead benchmark runs a job cold then warm in fresh processes and reads their compiling."""
    done = run_benchmark("overhead.py", "--jobs", "bandit", "--quick", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout)
    assert r["quick"] is True and r["repeats"] == 1 and "help" not in r
    cold, warm = r["jobs"]["bandit"]["cold"], r["jobs"]["bandit"]["warm"]
    assert cold["cache_hits"] == 0 and cold["cache_misses"] > 0
    assert warm["cache_hits"] == cold["cache_misses"] and warm["cache_misses"] == 0
    assert 0 < warm["compile"] < cold["compile"] and r["jobs"]["bandit"]["warm_over_cold_compile"] < 1
    for run in (cold, warm):
        assert run["wall"] > run["train"] > 0 and 0 < run["overhead_share"] < 1


def test_overhead_rejects_unknown_jobs():
    done = run_benchmark("overhead.py", "--jobs", "bandit,nope")
    assert done.returncode == 2 and "unknown jobs ['nope']" in done.stderr
