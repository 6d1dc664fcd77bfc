"""Every file of a real run folder, damaged (truncated, garbled, emptied, oversized), read back by
`qlearn.load`, `qlearn eval` and `qlearn runs`: one sentence naming the file, no traceback, no hang
(issue 14, item 5). main gave tracebacks (an empty checkpoint.npz, a truncated summary.json or
network.json, a .npy header claiming a huge shape, a Q-table of strings)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import qlearn
from qlearn.agents.dqn_config import DQNConfig
from qlearn.errors import QlearnError
from qlearn.runs.listing import list_runs
from qlearn.training import TrainConfig, run

SRC = Path(__file__).resolve().parents[2] / "src"
FILES = ("run.json", "summary.json", "qtable.npy", "metrics.csv", "checkpoint.npz")
DAMAGES = ["truncated", "garbled", "empty", "oversized", "nested"]
# Every file `qlearn train CartPole-v1 --algo dqn` writes (the fixture checks there are no others).
DEEP_FILES = ("run.json", "summary.json", "metrics.csv", "checkpoint.npz", "network.json", "params_best.msgpack",
              "params_final.msgpack")


def damaged(data: bytes, how: str) -> bytes:
    if how == "truncated":
        return data[: len(data) // 2]
    if how == "garbled":
        middle = len(data) // 2
        return data[:16] + bytes(b ^ 0x5A for b in data[16:middle]) + data[middle:]
    if how == "empty":
        return b""
    if how == "nested":  # JSON nested far deeper than Python's recursion limit
        return b"[" * 100_000 + b"]" * 100_000
    return data + b"\0" * (80 << 20)  # oversized: far more than any such file of this run


@pytest.fixture(scope="module")
def tabular_run(tmp_path_factory) -> Path:
    config = TrainConfig(env="FrozenLake-v1", episodes=100, seeds=2, eval_episodes=10, chunk_steps=256)
    return run(config, out=tmp_path_factory.mktemp("runs") / "good", progress=False).path


def read_back(folder: Path) -> None:
    """What `qlearn eval` reads (the load, its metrics), and a resume's checkpoint."""
    loaded = qlearn.load(folder)
    loaded.metrics()
    from qlearn import runs

    runs.load_checkpoint(folder, loaded.config, loaded.env, loaded.agents, loaded.record)


@pytest.mark.parametrize("how", DAMAGES)
@pytest.mark.parametrize("name", FILES)
def test_a_damaged_file_is_one_sentence_naming_it(tabular_run, tmp_path, name, how):
    folder = damaged_copy(tabular_run, tmp_path / "run", name, how)
    # Trailing bytes or a garble a format tolerates may read; a cut or empty file never does.
    read_is_one_sentence_naming(lambda: read_back(folder), name, tolerated=how in ("garbled", "oversized"))


def damaged_copy(run_folder: Path, folder: Path, name: str, how: str) -> Path:
    """A copy of `run_folder` at `folder` with its file `name` damaged `how` (see `damaged`)."""
    shutil.copytree(run_folder, folder)
    path = folder / name
    path.write_bytes(damaged(path.read_bytes(), how))
    return folder


def read_is_one_sentence_naming(read, name: str, tolerated: bool) -> None:
    """`read()` raises one sentence naming the file `name` (or, when `tolerated`, reads it), within seconds."""
    started = time.perf_counter()
    try:
        read()
    except QlearnError as error:
        assert name in str(error) and "\n" not in str(error).strip(), str(error)
    else:
        assert tolerated, f"a damaged {name} was read as if whole"
    assert time.perf_counter() - started < 10


def test_a_q_table_header_claiming_a_huge_shape_allocates_nothing(tabular_run, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(tabular_run, folder)
    header = {"descr": "<f4", "fortran_order": False, "shape": (10**6, 10**6, 4)}
    with open(folder / "qtable.npy", "wb") as file:
        np.lib.format.write_array_header_1_0(file, header)
    with pytest.raises(QlearnError, match="qtable.npy"):
        qlearn.load(folder)


def test_qlearn_eval_on_a_damaged_q_table_is_one_line_on_stderr(tabular_run, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(tabular_run, folder)
    np.save(folder / "qtable.npy", np.full((2, 16, 4), "x"))  # a Q-table of strings
    done = subprocess.run([sys.executable, "-m", "qlearn.cli", "eval", str(folder), "--episodes", "5"],
                          capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(SRC)})
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "qtable.npy" in done.stderr and "strings" in done.stderr


# -- a deep run's folder ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def deep_run(tmp_path_factory) -> Path:
    config = TrainConfig(env="CartPole-v1", algo="dqn", steps=2000, seeds=1, eval_episodes=5,
                         dqn=DQNConfig(hidden=(16,), buffer_size=2000))
    folder = run(config, out=tmp_path_factory.mktemp("runs") / "deep", progress=False).path
    assert sorted(p.name for p in folder.iterdir()) == sorted(DEEP_FILES)
    return folder


def read_back_deep(folder: Path, name: str) -> None:
    """`qlearn.load` with the parameters `name` holds, its metrics, a resume's checkpoint, and the
    listing `qlearn runs` shows (which skips or names a broken folder, never fails)."""
    loaded = qlearn.load(folder, params="final" if name == "params_final.msgpack" else "best")
    loaded.metrics()
    from qlearn import runs

    runs.load_checkpoint(folder, loaded.config, loaded.env, loaded.agents, loaded.record)


def assert_one_sentence_naming(folder: Path, name: str, tolerated: bool) -> None:
    listing = list_runs(folder.parent)  # the listing never fails; it names a folder it cannot show whole
    assert [row["run_dir"] for row in listing.rows] in ([str(folder)], []) and all(str(folder) in b for b in listing.broken)
    read_is_one_sentence_naming(lambda: read_back_deep(folder, name), name, tolerated)


@pytest.mark.parametrize("how", DAMAGES)
@pytest.mark.parametrize("name", DEEP_FILES)
def test_a_damaged_file_of_a_deep_run_is_one_sentence_naming_it(deep_run, tmp_path, name, how):
    folder = damaged_copy(deep_run, tmp_path / "deep", name, how)
    # Trailing bytes or a garble a format tolerates may read; a cut, empty or nested file never does.
    assert_one_sentence_naming(folder, name, tolerated=how in ("garbled", "oversized"))


WRONG = [None, "text", [], {}, -1, 2.5, 10**12, ["a"], [0], [10**9, 10**9]]


@pytest.mark.parametrize("value", WRONG, ids=[json.dumps(v) for v in WRONG])
@pytest.mark.parametrize("key", [None, "kind", "n_actions", "hidden", "dueling"])
def test_a_network_description_of_wrong_types_or_sizes_is_one_sentence(deep_run, tmp_path, key, value):
    """network.json's "network" (or one of its fields) replaced: refused naming the file, before
    anything is allocated (10^12 actions, or two layers of 10^9 units, would take terabytes)."""
    folder = tmp_path / "deep"
    shutil.copytree(deep_run, folder)
    info = json.loads((folder / "network.json").read_text())
    if key is None:
        info["network"] = value
    else:
        info["network"][key] = value
    (folder / "network.json").write_text(json.dumps(info))
    assert_one_sentence_naming(folder, "network.json", tolerated=False)


def test_qlearn_eval_on_a_deep_run_with_a_damaged_network_is_one_line_on_stderr(deep_run, tmp_path):
    folder = tmp_path / "deep"
    shutil.copytree(deep_run, folder)
    (folder / "network.json").write_bytes((folder / "network.json").read_bytes()[:40])
    done = subprocess.run([sys.executable, "-m", "qlearn.cli", "eval", str(folder), "--episodes", "2"],
                          capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(SRC)})
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "network.json" in done.stderr and len(done.stderr.strip().splitlines()) <= 2, done.stderr


def test_a_run_record_without_its_env_or_algo_is_not_read_as_the_defaults(deep_run, tmp_path):
    """A config emptied to {} used to load as TrainConfig's defaults (a Taxi Q-table run) and then
    blame a missing qtable.npy."""
    folder = tmp_path / "deep"
    shutil.copytree(deep_run, folder)
    record = json.loads((folder / "run.json").read_text())
    (folder / "run.json").write_text(json.dumps({**record, "config": {}}))
    with pytest.raises(QlearnError, match=r"run\.json has no env name"):
        qlearn.load(folder)


def test_a_metrics_file_padded_past_its_episodes_is_refused_by_its_size(tabular_run, tmp_path):
    # 2 seeds x 100 episodes: a few kB of rows; 80 MB more is refused before pandas parses any of it.
    folder = damaged_copy(tabular_run, tmp_path / "run", "metrics.csv", "oversized")
    started = time.perf_counter()
    with pytest.raises(QlearnError, match=r"metrics.csv is 80 MiB, more than the 264 KiB such a file may have"):
        qlearn.load(folder).metrics()
    assert time.perf_counter() - started < 1
