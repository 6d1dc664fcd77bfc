"""Serialised programs (`qlearn.cache.programs`): a warm run traces nothing and computes the same
bytes; every kind of bad entry is rebuilt; two processes fill one cache at once; the compile table."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qlearn.cache import programs
from tests.cache.test_compilation_cache import ROOT, _env

# A run through every program a native tabular run compiles: lanes, chunk, evaluation. It prints
# the traces of qlearn's programs, where each came from, and the bytes it saved.
RUN = """
import hashlib, json, sys
import qlearn
from qlearn.cache import programs
config = qlearn.TrainConfig(env="FrozenLake-v1", episodes=60, seeds=2, eval_episodes=20)
done = qlearn.run(config, out=sys.argv[1], progress=False)
files = {name: hashlib.sha256(open(f"{sys.argv[1]}/{name}", "rb").read()).hexdigest()
         for name in ("qtable.npy", "metrics.csv")}
print(json.dumps({"traces": programs.trace_counts(), "sources": programs.program_sources(), "files": files,
                  "eval": done.summary.to_dict()["eval"], "programs": done.summary.timings["programs"]}))
"""


def run_fresh(cache_dir, out, **extra) -> dict:
    done = subprocess.run([sys.executable, "-c", RUN, str(out)], env=_env(cache_dir, **extra), cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # two fresh processes
def test_a_warm_run_traces_nothing_and_saves_the_same_bytes(tmp_path):
    cold = run_fresh(tmp_path / "cache", tmp_path / "cold")
    warm = run_fresh(tmp_path / "cache", tmp_path / "warm")
    assert set(cold["sources"]) == {"start_lanes", "chunk", "evaluation"}
    assert set(cold["sources"].values()) == {"exported"} and all(n >= 1 for n in cold["traces"].values())
    assert warm["traces"] == {} and set(warm["sources"].values()) == {"loaded"}
    assert warm["files"] == cold["files"] and warm["eval"] == cold["eval"]
    # The compile table: the chunk's tracing is where the cold run spent it, and a warm one did not.
    assert cold["programs"]["chunk"]["source"] == "exported" and warm["programs"]["chunk"]["source"] == "loaded"
    assert warm["programs"]["chunk"]["trace"] < cold["programs"]["chunk"]["trace"]
    # The runs stored their three programs in their own folder (not the suite's, which every test
    # shares and fills).
    listed = subprocess.run([sys.executable, "-m", "qlearn.cli", "cache", "info", "--json"],
                            env=_env(tmp_path / "cache"), cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert json.loads(listed.stdout)["programs"]["entries"] == 3


def test_no_cache_traces_every_program_and_stores_none(tmp_path):
    # In this process: QLEARN_NO_CACHE is read at each compile.
    import os

    os.environ["QLEARN_NO_CACHE"] = "1"
    try:
        before = programs.trace_counts().get("doubled", 0)
        program = programs.compiled("doubled", lambda x: 2 * x, (jnp.arange(3.0),), structure=("doubled",))
        assert np.asarray(program(jnp.arange(3.0))).tolist() == [0.0, 2.0, 4.0]
    finally:
        del os.environ["QLEARN_NO_CACHE"]
    assert programs.trace_counts()["doubled"] == before + 1 and programs.program_sources()["doubled"] == "traced"


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("QLEARN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("QLEARN_NO_CACHE", raising=False)
    return tmp_path / "cache"


def scaled(x, y):
    """A program whose every output depends on both inputs: a wrong program shows."""
    return {"sum": jnp.sum(x) * y[1], "scaled": x * y[0]}


def compile_scaled(n: int, factor: float = 3.0):
    args = (jnp.arange(n, dtype=jnp.float32), jnp.full(2, factor, jnp.float32))
    program = programs.compiled("scaled", scaled, args, structure=("scaled", n))
    return program, args


def stored(cache_dir) -> list:
    return sorted((cache_dir / "programs").glob("scaled-*.jaxexport"))


def plant_truncated(path, other):
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])


def plant_altered(path, other):
    data = bytearray(path.read_bytes())
    data[-40] ^= 0xFF  # one flipped byte in the serialised program
    path.write_bytes(bytes(data))


def plant_other_version(path, other):
    head, _, rest = path.read_bytes()[len(programs.MAGIC):].partition(b"\n")
    meta = json.loads(head)
    meta["description"]["jax"] = "0.0.1"
    path.write_bytes(programs.MAGIC + json.dumps(meta).encode() + b"\n" + rest)


def plant_other_shapes(path, other):
    """A whole, well-formed entry, checksum and all, whose program takes other shapes."""
    head, _, _ = path.read_bytes()[len(programs.MAGIC):].partition(b"\n")
    other_head, _, other_payload = other.read_bytes()[len(programs.MAGIC):].partition(b"\n")
    meta, other_meta = json.loads(head), json.loads(other_head)
    meta["sha256"] = other_meta["sha256"]
    path.write_bytes(programs.MAGIC + json.dumps(meta).encode() + b"\n" + other_payload)


@pytest.mark.parametrize("plant", [plant_truncated, plant_altered, plant_other_version, plant_other_shapes],
                         ids=["truncated", "altered", "other version", "other shapes"])
def test_a_bad_entry_is_deleted_and_rebuilt(cache_dir, plant):
    program, args = compile_scaled(4)
    expected = jax.tree.map(np.asarray, program(*args))
    compile_scaled(5)  # an entry for other shapes, for the last plant
    five = [p for p in stored(cache_dir) if p.read_bytes() and b'float32[5]' in p.read_bytes()[:3000]][0]
    four = [p for p in stored(cache_dir) if p != five][0]
    plant(four, five)
    traces, rebuilt = programs.trace_counts()["scaled"], programs.rebuilt_entries()
    again, _ = compile_scaled(4)
    assert programs.rebuilt_entries() == rebuilt + 1 and programs.trace_counts()["scaled"] == traces + 1
    got = jax.tree.map(np.asarray, again(*args))
    assert got["sum"] == expected["sum"] and got["scaled"].tobytes() == expected["scaled"].tobytes()
    traces = programs.trace_counts()["scaled"]
    healed, _ = compile_scaled(4)  # the rebuilt entry is whole: read back, not traced
    assert programs.trace_counts()["scaled"] == traces and programs.program_sources()["scaled"] == "loaded"
    assert jax.tree.map(np.asarray, healed(*args))["sum"] == expected["sum"]


def test_the_key_holds_the_structure_and_the_argument_types(cache_dir):
    compile_scaled(4)
    compile_scaled(4)
    assert len(stored(cache_dir)) == 1
    programs.compiled("scaled", scaled, (jnp.arange(4, dtype=jnp.int32), jnp.ones(2, jnp.int32)),
                      structure=("scaled", 4))
    programs.compiled("scaled", scaled, (jnp.arange(4.0), jnp.ones(2)), structure=("scaled", "other"))
    assert len(stored(cache_dir)) == 3


def test_what_has_no_stable_description_is_compiled_but_not_stored(cache_dir):
    offset = 1.0
    closure = lambda x: x + offset  # noqa: E731
    program = programs.compiled("closure", scaled, (jnp.ones(2), jnp.ones(2)), structure=(closure,))
    assert float(program(jnp.ones(2), jnp.ones(2))["sum"]) == 2.0
    assert programs.program_sources()["closure"] == "traced" and not (cache_dir / "programs").exists()


def test_a_fingerprint_sees_what_a_repr_hides():
    import qlearn

    slippery, dry = qlearn.make("FrozenLake-v1"), qlearn.make("FrozenLake-v1", is_slippery=False)
    assert repr(slippery) == repr(dry) and programs.fingerprint(slippery) != programs.fingerprint(dry)
    assert programs.fingerprint(slippery) == programs.fingerprint(qlearn.make("FrozenLake-v1"))


FILL = """
import json, sys
import jax.numpy as jnp
from qlearn.cache import programs
def program(x):
    return jnp.cumsum(jnp.sin(x) ** 2)
compiled = programs.compiled("filled", program, (jnp.arange(64.0),), structure=("filled",))
print(json.dumps({"value": compiled(jnp.arange(64.0)).tolist(), "source": programs.program_sources()["filled"]}))
"""


@pytest.mark.slow  # two processes at once
def test_two_processes_fill_one_empty_cache_at_once(tmp_path):
    both = [subprocess.Popen([sys.executable, "-c", FILL], env=_env(tmp_path / "cache"), cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = []
    for process in both:
        out, err = process.communicate(timeout=300)
        assert process.returncode == 0, err[-3000:]
        outs.append(json.loads(out.strip().splitlines()[-1]))
    assert outs[0]["value"] == outs[1]["value"]
    assert {o["source"] for o in outs} <= {"exported", "loaded"}
    assert len(list((tmp_path / "cache" / "programs").glob("filled-*.jaxexport"))) == 1
    assert not list((tmp_path / "cache" / "programs").glob(".tmp-*"))
