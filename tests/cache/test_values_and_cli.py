"""The per-env value cache (the optimum, the random policy's value) and `qlearn cache info/clear`."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import qlearn
from qlearn import mdp
from qlearn.cache import folder
from qlearn.cli.cache import cache_app

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """An empty cache folder of this test's own, cache on."""
    monkeypatch.setenv("QLEARN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("QLEARN_NO_CACHE", raising=False)
    return tmp_path / "cache"


def stored(cache_dir: Path) -> list[Path]:
    return sorted((cache_dir / "values").glob("*.npz"))


def assert_same_solution(a: mdp.Solution, b: mdp.Solution) -> None:
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), field.name
        else:
            assert x == y or (x != x and y != y), field.name  # nan == nan here


def fresh_solution(env_id: str, gamma: float, **kwargs) -> mdp.Solution:
    env = qlearn.make(env_id, **kwargs)
    return mdp.solve(env.transition_table(), env.spec.max_steps, gamma, env_id=env.spec.id)


def test_the_cached_optimum_is_value_iterations_and_is_read_back(cache_dir, monkeypatch):
    first = mdp.optimal("FrozenLake-v1", gamma=0.95)
    assert_same_solution(first, fresh_solution("FrozenLake-v1", 0.95))
    assert len(stored(cache_dir)) == 1

    def no_solving(*args, **kwargs):
        raise AssertionError("value iteration ran although the optimum is cached")

    monkeypatch.setattr(mdp, "solve", no_solving)
    assert_same_solution(mdp.optimal("FrozenLake-v1", gamma=0.95), first)


def test_the_key_holds_gamma_options_and_the_table(cache_dir):
    plain = mdp.optimal("FrozenLake-v1", gamma=0.95)
    other_gamma = mdp.optimal("FrozenLake-v1", gamma=0.5)
    dry = mdp.optimal("FrozenLake-v1", gamma=0.95, is_slippery=False)
    assert_same_solution(other_gamma, fresh_solution("FrozenLake-v1", 0.5))
    assert_same_solution(dry, fresh_solution("FrozenLake-v1", 0.95, is_slippery=False))
    assert dry.success_rate == 1.0 > plain.success_rate
    # An env object is keyed by its table too: its own map is not confused with the id's.
    env = qlearn.make("FrozenLake-v1", desc=["SFFF", "FHFH", "FFFF", "HFFG"])
    assert_same_solution(mdp.optimal(env, gamma=0.95),
                         mdp.solve(env.transition_table(), env.spec.max_steps, 0.95, env_id=env.spec.id))
    assert len(stored(cache_dir)) == 4


@pytest.mark.parametrize("damage", ["truncate", "overwrite", "empty", "foreign"])
def test_a_damaged_entry_is_recomputed_and_replaced(cache_dir, damage):
    expected = mdp.optimal("CliffWalking-v1")
    (path,) = stored(cache_dir)
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "overwrite":
        path.write_bytes(data[:100] + b"\xff" * 200 + data[300:])
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # a valid .npz of the wrong shape, as from another layout
        np.savez(path, q=np.zeros(3))
    assert_same_solution(mdp.optimal("CliffWalking-v1"), expected)
    assert_same_solution(mdp.optimal("CliffWalking-v1"), expected)  # and now from the new entry
    with np.load(path, allow_pickle=False) as replaced:  # a whole entry again
        assert {"q", "v", "policy"} <= set(replaced.files)


def test_the_random_policy_value_is_exact_and_cached(cache_dir):
    env = qlearn.make("Taxi-v4")
    table = env.transition_table()
    uniform = np.full((table.n_states, table.n_actions), 1.0 / table.n_actions)
    expected = mdp.evaluate_policy(table, uniform, env.spec.max_steps)
    assert mdp.random_policy_value(env) == expected
    assert len(stored(cache_dir)) == 1
    assert mdp.random_policy_value(qlearn.make("Taxi-v4")) == expected


def test_no_cache_stores_no_values(cache_dir, monkeypatch):
    monkeypatch.setenv("QLEARN_NO_CACHE", "1")
    assert_same_solution(mdp.optimal("FrozenLake-v1"), fresh_solution("FrozenLake-v1", 0.99))
    assert not cache_dir.exists()


def fill(cache_dir: Path) -> None:
    """Two fake compiled entries (one with JAX's atime file), one exported program, one value entry,
    and a user's own file."""
    (cache_dir / "xla").mkdir(parents=True)
    (cache_dir / "xla" / "jit_a-1-cache").write_bytes(b"x" * 1000)
    (cache_dir / "xla" / "jit_b-2-cache").write_bytes(b"x" * 500)
    (cache_dir / "xla" / "jit_b-2-atime").write_bytes(b"t" * 8)
    (cache_dir / "programs").mkdir()
    (cache_dir / "programs" / "chunk-abc.jaxexport").write_bytes(b"p" * 300)
    (cache_dir / "values").mkdir()
    (cache_dir / "values" / "optimum-Taxi-v4-abc.npz").write_bytes(b"v" * 100)
    (cache_dir / "notes.txt").write_text("mine")


def test_cache_info_reports_where_and_how_big(cache_dir):
    fill(cache_dir)
    result = CliRunner().invoke(cache_app, ["info", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["path"] == str(cache_dir) and data["enabled"] is True
    assert data["compiled"] == {"path": str(cache_dir / "xla"), "entries": 2, "bytes": 1508}
    assert data["programs"] == {"path": str(cache_dir / "programs"), "entries": 1, "bytes": 300}
    assert data["values"] == {"path": str(cache_dir / "values"), "entries": 1, "bytes": 100}
    assert data["entries"] == 4 and data["bytes"] == 1908
    text = CliRunner().invoke(cache_app, ["info"]).output
    assert str(cache_dir) in text and "(on)" in text and "1.9 kB" in text and "exported programs: 1" in text


def test_cache_clear_removes_only_the_caches_files(cache_dir):
    fill(cache_dir)
    result = CliRunner().invoke(cache_app, ["clear", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output) == {"path": str(cache_dir), "removed_entries": 4, "removed_bytes": 1908}
    assert sorted(p.name for p in cache_dir.iterdir()) == ["notes.txt"]
    assert folder.info()["entries"] == 0
    again = CliRunner().invoke(cache_app, ["clear"])
    assert again.exit_code == 0 and "Removed 0 cache entries (0 B)" in again.output


def test_the_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("QLEARN_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert folder.cache_dir() == tmp_path / "xdg" / "qlearn"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert folder.cache_dir() == tmp_path / "home" / ".cache" / "qlearn"
    for word, on in (("1", False), ("yes", False), ("0", True), ("false", True), ("", True)):
        monkeypatch.setenv("QLEARN_NO_CACHE", word)
        assert folder.enabled() is on


def test_the_cache_commands_import_no_jax():
    """`qlearn.cli.cache` and `qlearn.cache` alone (whatever `qlearn/__init__` imports) load no JAX."""
    code = ("import sys, types; package = types.ModuleType('qlearn'); package.__path__ = [sys.argv[1]]; "
            "sys.modules['qlearn'] = package; import qlearn.cli.cache, qlearn.cache; "
            "heavy = ('jax', 'flax', 'optax', 'matplotlib', 'pandas', 'numpy'); "
            "print([m for m in heavy if m in sys.modules])")
    done = subprocess.run([sys.executable, "-c", code, str(ROOT / "src" / "qlearn")], capture_output=True,
                          text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
