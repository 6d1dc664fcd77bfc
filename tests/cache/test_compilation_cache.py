"""The persistent compilation cache: fresh processes share it, safely, and it can be turned off.

Each test runs a small compiled program in fresh Python processes (as a user's repeated command
does) with its own temporary QLEARN_CACHE_DIR, and reads `qlearn.cache.compile_stats()` back.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# A program that takes a noticeable time to compile (a scan of MLP steps, a sort)
# beside JAX's own small ones (seeding the key). It prints its value and the compile statistics.
PROGRAM = """
import json, sys
if "--jax-first" in sys.argv:
    import jax
import qlearn
import jax
import jax.numpy as jnp
from qlearn.cache import compile_stats

@jax.jit
def program(key):
    w1 = jax.random.normal(key, (16, 32))
    w2 = jax.random.normal(key, (32, 16))
    def step(x, _):
        x = jnp.tanh(jnp.tanh(x @ w1) @ w2)
        return x, jnp.sum(x ** 2)
    x, squares = jax.lax.scan(step, jax.random.normal(key, (8, 16)), None, length=20)
    return jnp.sum(squares) + jnp.sum(jnp.sort(x, axis=1) * jnp.arange(16))

print(json.dumps({"value": float(program(jax.random.key(0))), **compile_stats()}))
"""


def _env(cache_dir: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("QLEARN_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    env.pop("XLA_FLAGS", None)  # qlearn sets its own, as in a user's shell
    env["QLEARN_CACHE_DIR"] = str(cache_dir)
    # JAX writes a GPU autotuning folder inside the cache folder into the key, so a copied folder
    # would miss; without that GPU-only feature the key does not depend on where the folder is.
    env["JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES"] = "none"
    env.update(extra)
    return env


def start(cache_dir: Path, *args: str, **extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", PROGRAM, *args], env=_env(cache_dir, **extra), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(process: subprocess.Popen) -> dict:
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err[-3000:]
    # JAX only warns about a cache entry it cannot read or write; none may occur here.
    assert "persistent compilation cache" not in err, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def run(cache_dir: Path, *args: str, **extra: str) -> dict:
    return finish(start(cache_dir, *args, **extra))


def entries(cache_dir: Path) -> list[Path]:
    return sorted((cache_dir / "xla").glob("*-cache"))


@pytest.fixture(scope="module")
def cold(tmp_path_factory):
    """One cold run into an empty cache: (cache folder, its stats)."""
    cache_dir = tmp_path_factory.mktemp("cold") / "cache"
    return cache_dir, run(cache_dir)


def test_a_cold_run_compiles_and_fills_the_cache(cold):
    cache_dir, stats = cold
    assert stats["cache_hits"] == 0 and stats["cache_misses"] >= 2 and not stats["warm"]
    assert stats["cache_dir"] == str(cache_dir / "xla")
    assert len(entries(cache_dir)) == stats["cache_misses"]  # every program stored, however quick


def test_a_second_process_is_served_from_the_cache(cold):
    cache_dir, first = cold
    second = run(cache_dir)
    assert second["value"] == first["value"]
    assert second["warm"] and second["cache_hits"] == first["cache_misses"] and second["cache_misses"] == 0
    assert second["compile_seconds"] < 0.5 * first["compile_seconds"]


def test_corrupted_entries_are_recompiled_and_replaced(cold, tmp_path):
    cache_dir = tmp_path / "cache"
    shutil.copytree(cold[0], cache_dir)
    damaged = entries(cache_dir)
    for i, path in enumerate(damaged):  # half overwritten in the middle, half truncated
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 3] if i % 2 else data[:20] + b"\x00garbage" * 8 + data[84:])
    again = run(cache_dir)
    assert again["value"] == cold[1]["value"]
    assert again["corrupt_entries"] == len(damaged) == again["cache_misses"] and again["cache_hits"] == 0
    healed = run(cache_dir)  # the damaged entries were replaced by whole ones
    assert healed["warm"] and healed["corrupt_entries"] == 0 and healed["value"] == cold[1]["value"]


@pytest.mark.slow  # three processes, two at once
def test_two_processes_fill_one_empty_cache_at_once(tmp_path):
    cache_dir = tmp_path / "cache"
    both = [start(cache_dir), start(cache_dir)]
    first, second = (finish(p) for p in both)
    assert first["value"] == second["value"]
    assert not list((cache_dir / "xla").glob(".tmp-*"))  # no half-written files left behind
    third = run(cache_dir)
    assert third["warm"] and third["value"] == first["value"]


def test_no_cache_writes_nothing(tmp_path):
    cache_dir = tmp_path / "cache"
    stats = run(cache_dir, QLEARN_NO_CACHE="1")
    assert not cache_dir.exists()
    assert stats["cache_dir"] is None and stats["cache_hits"] == 0


def test_the_users_own_jax_cache_folder_wins(tmp_path):
    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    # JAX's own threshold would skip programs that compile in under a second; the user asks for all
    run(ours, JAX_COMPILATION_CACHE_DIR=str(theirs), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    assert not ours.exists() and list(theirs.iterdir())


@pytest.mark.slow  # two cold-ish processes (JAX first means no qlearn XLA flags: other programs)
def test_jax_imported_before_qlearn_still_uses_the_cache(tmp_path):
    cache_dir = tmp_path / "cache"
    first = run(cache_dir, "--jax-first")
    second = run(cache_dir, "--jax-first")
    assert first["cache_dir"] == str(cache_dir / "xla") and entries(cache_dir)
    assert second["warm"] and second["value"] == first["value"]


TRAIN = """
import json, qlearn
from qlearn.cache import compile_stats
result = qlearn.train(env="Taxi-v4", episodes=2000, seeds=2)
print(json.dumps({"returns": float(result.lanes.metrics.sum()), **compile_stats()}))
"""


@pytest.mark.slow
def test_a_repeated_training_run_compiles_a_small_fraction(tmp_path):
    """The issue's promise on a real job: the second identical run compiles far less."""
    env = _env(tmp_path / "cache")
    runs = [subprocess.run([sys.executable, "-c", TRAIN], env=env, cwd=ROOT, capture_output=True, text=True,
                           timeout=600) for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[-1].stderr[-3000:]
    cold, warm = (json.loads(r.stdout.strip().splitlines()[-1]) for r in runs)
    assert warm["returns"] == cold["returns"]
    assert warm["warm"] and warm["cache_hits"] == cold["cache_misses"]
    assert warm["compile_seconds"] < 0.25 * cold["compile_seconds"]
