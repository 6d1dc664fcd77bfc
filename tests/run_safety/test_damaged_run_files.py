"""Every file of a real run folder, damaged (truncated, garbled, emptied, oversized), read back by
`qlearn.load`, `qlearn eval` and `qlearn runs`: one sentence naming the file, no traceback, no hang
(issue 14, item 5). main gave tracebacks (an empty checkpoint.npz, a truncated summary.json or
network.json, a .npy header claiming a huge shape, a Q-table of strings)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import qlearn
from qlearn.errors import QlearnError
from qlearn.training import TrainConfig, run

SRC = Path(__file__).resolve().parents[2] / "src"
FILES = ("run.json", "summary.json", "qtable.npy", "metrics.csv", "checkpoint.npz")
DEEP_FILES = ("network.json", "params_best.msgpack")


def damaged(data: bytes, how: str) -> bytes:
    if how == "truncated":
        return data[: len(data) // 2]
    if how == "garbled":
        middle = len(data) // 2
        return data[:16] + bytes(b ^ 0x5A for b in data[16:middle]) + data[middle:]
    if how == "empty":
        return b""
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


@pytest.mark.parametrize("how", ["truncated", "garbled", "empty", "oversized"])
@pytest.mark.parametrize("name", FILES)
def test_a_damaged_file_is_one_sentence_naming_it(tabular_run, tmp_path, name, how):
    folder = tmp_path / "run"
    shutil.copytree(tabular_run, folder)
    path = folder / name
    path.write_bytes(damaged(path.read_bytes(), how))
    started = time.perf_counter()
    try:
        read_back(folder)
    except QlearnError as error:
        assert name in str(error) and "\n" not in str(error).strip()
    else:  # trailing bytes or a garble a format tolerates may read; a cut or empty file never
        assert how in ("garbled", "oversized")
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
