"""Where the time went: `qlearn.timings`, the evaluation's compiled programs, and every command's
`timings` and `--profile` (issue 11)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from qlearn import timings
from tests.cache.test_compilation_cache import ROOT, _env

KEYS = {"import", "compile", "trace", "train", "evaluate", "save", "other", "total", "cache_warm", "programs"}


def test_phases_are_exclusive_and_add_up_to_the_total():
    watch = timings.Stopwatch()
    with timings.phase("evaluate"):
        time.sleep(0.05)
        with timings.phase("save"):  # nested: its time is the save's, not the evaluation's too
            time.sleep(0.1)
        time.sleep(0.2)
        timings.add("train", 0.2)  # timed by the caller: not the evaluation's either
    spent = watch.timings()
    assert set(spent) == KEYS
    assert 0.1 <= spent["save"] < 0.2
    assert 0.05 <= spent["evaluate"] < 0.1  # 0.35 s would mean the nested ones counted twice
    assert spent["train"] == pytest.approx(0.2)
    parts = sum(spent[k] for k in KEYS - {"total", "cache_warm", "programs"})
    assert parts == pytest.approx(spent["total"], abs=1e-6) or spent["other"] == 0.0


def test_the_process_age_counts_from_the_interpreters_start():
    done = subprocess.run([sys.executable, "-c", "import time; time.sleep(0.3); from qlearn import timings; "
                           "print(timings.process_seconds())"], env=_env(ROOT / ".unused"), cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert 0.3 <= float(done.stdout) < 30


def test_the_profile_table_names_every_phase():
    text = timings.table({"import": 1.0, "compile": 2.0, "trace": 0.5, "train": 4.0, "evaluate": 1.0,
                          "save": 0.5, "other": 1.0, "total": 10.0, "cache_warm": True})
    assert "train         4.00     40%" in text and "total        10.00" in text and "cache warm" in text


@pytest.mark.slow
def test_evaluation_is_one_program_and_a_second_run_compiles_nothing(tmp_path):
    """A quickstart-sized run's evaluation asks for one compiled program; the same run again in
    the same process has every program it needs already (no cache miss) and says so."""
    import qlearn
    from qlearn.cache import compile_stats
    from qlearn.evaluation import evaluate

    config = qlearn.TrainConfig(env="Taxi-v4", episodes=300, seeds=4, alpha=0.1, gamma=0.9, epsilon=0.1)
    first = qlearn.run(config, out=tmp_path / "first", progress=False)
    before = compile_stats()
    evaluate(first.result, episodes=50, seed=7)
    after = compile_stats()
    asked = lambda stats: stats["cache_hits"] + stats["cache_misses"]  # noqa: E731
    assert asked(after) - asked(before) == 1
    second = qlearn.run(config, out=tmp_path / "second", progress=False)
    assert compile_stats()["cache_misses"] == after["cache_misses"]
    assert second.summary.timings["cache_warm"] is True
    assert second.summary.to_dict()["eval"] == first.summary.to_dict()["eval"]
    saved = json.loads((tmp_path / "second" / "summary.json").read_text())["timings"]
    assert saved["save"] is None and saved["evaluate"] >= 0  # the file cannot time its own writing


def _qlearn(cache_dir, *args, timeout=600):
    return subprocess.run([sys.executable, "-m", "qlearn.cli", *map(str, args)], env=_env(cache_dir), cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_a_second_train_in_a_fresh_process_is_warm_and_compiles_less(tmp_path):
    runs = [_qlearn(tmp_path / "cache", "train", "FrozenLake-v1", "--episodes", "300", "--seeds", "2", "--json",
                    "--profile", "--out", tmp_path / f"run{i}") for i in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[-1].stderr[-2000:]
    cold, warm = (json.loads(r.stdout)["timings"] for r in runs)
    assert set(cold) == KEYS and cold["cache_warm"] is False and warm["cache_warm"] is True
    assert warm["compile"] < 0.5 * cold["compile"]
    assert cold["total"] >= cold["train"] > 0 and cold["import"] > 0
    assert "phase" in runs[0].stderr and "compile" in runs[0].stderr and "cache cold" in runs[0].stderr
    for name in ("qtable.npy", "metrics.csv"):  # a program from the cache computes what a fresh compile does
        assert (tmp_path / "run0" / name).read_bytes() == (tmp_path / "run1" / name).read_bytes(), name


@pytest.mark.slow
def test_every_computing_command_reports_timings(tmp_path):
    cache = tmp_path / "cache"
    run_dir = tmp_path / "run"
    log = tmp_path / "log.csv"
    log.write_text("x,action,propensity,reward\n" + "".join(f"{i % 3},{i % 2},0.5,{i % 5 == 0:d}\n" for i in range(60)))
    commands = [
        ["train", "FrozenLake-v1", "--episodes", "200", "--seeds", "2", "--out", run_dir],
        ["eval", run_dir, "--episodes", "20"],
        ["optimal", "FrozenLake-v1"],
        ["tune", "FrozenLake-v1", "--grid", "alpha=0.1,0.5", "--seeds", "2", "--episodes", "100", "--out",
         tmp_path / "tune"],
        ["bandit", "simulate", "--arms", "0.1,0.2", "--strategies", "thompson", "--horizon", "50", "--runs", "5"],
        ["bandit", "abtest", "versus", "--arms", "0.1,0.2", "--horizon", "200", "--runs", "3"],
        ["bandit", "offline", log, "--estimators", "ips"],
        ["compare", run_dir],
        ["report", run_dir, "--out", tmp_path / "report.html"],
    ]
    for command in commands:
        done = _qlearn(cache, *command, "--json")
        assert done.returncode == 0, (command, done.stderr[-2000:])
        reported = json.loads(done.stdout)["timings"]
        assert set(reported) == KEYS, command
        assert reported["total"] >= reported["import"] > 0, command
