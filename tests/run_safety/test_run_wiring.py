"""`qlearn.run` and `qlearn train` with the run-safety blocks wired in (issue 14, items 2, 3, 5,
6, 7, 9): one writer per folder, an overwrite that keeps the old run, divergence and non-finite
options, a full disk, repeated Ctrl-C while compiling, `qlearn runs` past a broken folder, and
memory refused up front. Each reproduces a failure of main before the wiring."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qlearn.agents.dqn_config import DQNConfig
from qlearn.errors import QlearnError, RunFolderBusy, RunInterrupted, StorageError, TrainingDiverged
from qlearn.runs.folder import lock_path
from qlearn.training import TrainConfig, run

SRC = Path(__file__).resolve().parents[2] / "src"
CHILDREN = Path(__file__).with_name("children.py")
SMALL = dict(env="FrozenLake-v1", episodes=150, seeds=2, gamma=0.9, epsilon=0.1, eval_episodes=20, chunk_steps=256)


def child_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(SRC)}


def qlearn(*args: str, env: dict[str, str] | None = None, **options) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "qlearn.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env or child_env(), **options)


@pytest.fixture(scope="module")
def old_run(tmp_path_factory) -> Path:
    return run(TrainConfig(**SMALL), out=tmp_path_factory.mktemp("runs") / "old", progress=False).path


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def test_a_second_writer_is_refused_naming_the_holders_pid(tmp_path):
    # main: an empty --out passed the existing-run check, so two trainings wrote one folder.
    folder = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, str(CHILDREN), "hold", str(folder)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=child_env())
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(RunFolderBusy, match=f"pid {holder.pid}"):
            run(TrainConfig(**SMALL), out=folder, progress=False)
        assert not any(folder.iterdir())  # the refused run wrote nothing
    finally:
        holder.communicate(timeout=30)


def test_a_failing_overwrite_keeps_the_old_run(old_run):
    # main: --overwrite deleted the old run's files before the new one had succeeded.
    before = folder_bytes(old_run)

    def fail_late(result):
        raise RuntimeError("out of memory, say")

    with pytest.raises(RuntimeError):
        run(TrainConfig(**{**SMALL, "episodes": 300}), out=old_run, overwrite=True, progress=False, on_chunk=fail_late)
    assert folder_bytes(old_run) == before
    assert sorted(path.name for path in old_run.parent.iterdir()) == ["old"]  # no partial folder left


@pytest.mark.parametrize("value", [math.inf, math.nan])
def test_a_non_finite_learning_rate_is_refused_before_anything_is_written(tmp_path, value):
    # main: --learning-rate inf trained to every parameter NaN and exit status 0.
    config = TrainConfig(env="CartPole-v1", algo="dqn", steps=2000, dqn=DQNConfig(learning_rate=value))
    with pytest.raises(QlearnError, match=r"--learning-rate \(dqn.learning_rate\) is (inf|nan)"):
        run(config, out=tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_diverging_dqn_stops_with_a_sentence_and_keeps_a_finite_checkpoint(tmp_path):
    # No gradient step in the first chunk (learning starts at step 1,500): its checkpoint is
    # finite; the first steps of the second chunk, at a learning rate of 1e30, are not.
    config = TrainConfig(env="CartPole-v1", algo="dqn", seeds=2, steps=3000, eval_every=1000, solve_episodes=2,
                         dqn=DQNConfig(learning_rate=1e30, learning_starts=1500, hidden=(16,)))
    with pytest.raises(TrainingDiverged) as raised:
        run(config, out=tmp_path / "run", progress=False)
    message, first = str(raised.value), raised.value.lanes[0]
    assert first.step > 1500 and message.startswith(f"Seed {first.seed} diverged by step {first.step:,}")
    assert "the last checkpoint with finite numbers is kept" in message and "smaller --learning-rate" in message
    assert len(raised.value.lanes) == 2
    saved = np.load(tmp_path / "run" / "checkpoint.npz")
    # (solved_seconds is NaN by design for a lane not solved yet: only the training state counts)
    floats = [saved[name] for name in saved.files if name.startswith(("lanes.", "best_params."))
              and saved[name].dtype.kind == "f"]
    assert floats and all(np.all(np.isfinite(leaf)) for leaf in floats)


def mount_tmpfs(where: Path, size: str) -> None:
    where.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip() or 'mount refused'})")


def test_a_full_disk_keeps_the_finished_trainings_checkpoint_and_resumes(tmp_path):
    # main: a full disk was a traceback and lost the finished training (only chunk 1 survived).
    disk = tmp_path / "disk"
    mount_tmpfs(disk, "2m")
    try:
        config = TrainConfig(**{**SMALL, "episodes": 1500, "chunk_steps": 4096})
        folder = disk / "run"

        def fill_the_disk_at_the_end(result):
            if np.all(result.episodes_done >= config.episodes):  # leave room for one checkpoint and run.json
                room = (folder / "checkpoint.npz").stat().st_size + (folder / "run.json").stat().st_size + 8192
                free = shutil.disk_usage(disk).free
                (disk / "filler").write_bytes(b"\0" * max(0, free - room))

        with pytest.raises(StorageError) as raised:
            run(config, out=folder, progress=False, on_chunk=fill_the_disk_at_the_end)
        assert raised.value.checkpoint_kept and f"--resume {folder}" in str(raised.value)
        assert "the disk is full" in str(raised.value)
        record = json.loads((folder / "run.json").read_text())
        assert record["status"] == "running" and min(record["episodes_done"]) >= config.episodes
        (disk / "filler").unlink()
        resumed = run(resume=folder, progress=False)
        assert len(resumed.result.chunk_log) == len(record["chunks"])  # nothing trained again
        assert json.loads((folder / "run.json").read_text())["status"] == "finished"
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


@pytest.mark.slow
def test_repeated_ctrl_c_while_compiling_never_crashes_nor_claims_a_save(tmp_path):
    # main: two quick Ctrl-Cs during compilation said "every finished chunk is saved" over an
    # empty folder, and sometimes the process died with SIGSEGV.
    # A private, empty program cache keeps the compile cold: with the shared cache warmed by earlier
    # tests, CI's child finished its first chunk before the signals came, and (rightly) said so.
    folder = tmp_path / "run"
    child = qlearn("train", "CartPole-v1", "--algo", "dqn", "--steps", "20000", "--seeds", "2", "--out", str(folder),
                   "--json", env={**child_env(), "QLEARN_CACHE_DIR": str(tmp_path / "cache")})
    deadline = time.monotonic() + 120
    while not lock_path(folder).exists():  # the folder is locked: compiling is about to start
        assert child.poll() is None and time.monotonic() < deadline, child.stderr.read()
        time.sleep(0.01)
    for _ in range(3):
        child.send_signal(signal.SIGINT)
        time.sleep(0.2)
    out, err = child.communicate(timeout=120)
    assert child.returncode == 130, err
    assert "Traceback" not in err
    assert "every finished chunk" not in err and "nothing was saved yet" in err
    assert not folder.exists() and not lock_path(folder).exists()


def test_qlearn_runs_lists_the_others_and_names_a_malformed_run_json(old_run, tmp_path):
    # main: one malformed run.json made `qlearn runs` list nothing (AttributeError).
    root = tmp_path / "root"
    shutil.copytree(old_run, root / "good")
    (root / "broken").mkdir()
    (root / "broken" / "run.json").write_text('{"kind": "qlearn-run", "config": ["FrozenLake-v1"]}')
    out, err = qlearn("runs", "--root", str(root), "--json").communicate(timeout=60)
    assert [row["run_dir"] for row in json.loads(out)] == [str(root / "good")]
    assert str(root / "broken") in err and "Traceback" not in err


def test_memory_for_every_lane_is_refused_within_a_second(monkeypatch):
    # main: --buffer-size 1000000000 took gigabytes or died with MemoryError.
    from qlearn.training.build import prepare

    monkeypatch.setenv("QLEARN_MAX_MEMORY", "1G")
    config = TrainConfig(env="CartPole-v1", algo="dqn", seeds=4, steps=1000, dqn=DQNConfig(buffer_size=8_000_000))
    episodes = TrainConfig(**{**SMALL, "episodes": 2_000_000_000, "seeds": 4})
    # Once untimed: the first call imports the envs and agents (about a second on a slow host).
    with pytest.raises(QlearnError, match="4 lanes .* replay buffer of 8,000,000 transitions"):
        prepare(config)
    started = time.perf_counter()
    with pytest.raises(QlearnError, match="4 lanes .* replay buffer of 8,000,000 transitions"):
        prepare(config)
    with pytest.raises(QlearnError, match="per-episode metrics"):
        prepare(episodes)
    assert time.perf_counter() - started < 1.0  # refused before allocating: gigabytes would take seconds


def test_an_interrupted_overwrite_keeps_both_runs_and_its_resume_swaps_the_new_one_in(old_run, tmp_path):
    # The issue: Ctrl-C during --overwrite left nothing to resume; now the old run stays, the new
    # run's chunks wait in X.partial, and --resume of that partial finishes it and swaps it in.
    folder = tmp_path / "X"
    shutil.copytree(old_run, folder)
    before = folder_bytes(folder)
    longer = TrainConfig(**{**SMALL, "episodes": 300})

    def press_ctrl_c(result):
        if len(result.chunk_log) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # stops after the next chunk, as a press would

    with pytest.raises(RunInterrupted) as interrupted:
        run(longer, out=folder, overwrite=True, progress=False, on_chunk=press_ctrl_c)
    partial = tmp_path / "X.partial"
    assert folder_bytes(folder) == before and (partial / "checkpoint.npz").is_file()
    assert interrupted.value.run_dir == partial
    assert f"{folder} still holds the previous run" in str(interrupted.value)
    assert f"qlearn train FrozenLake-v1 --resume {partial}" in str(interrupted.value)
    resumed = run(resume=partial, progress=False)
    assert resumed.path == folder and sorted(p.name for p in tmp_path.iterdir()) == ["X"]
    record = json.loads((folder / "run.json").read_text())
    assert record["status"] == "finished" and record["config"]["episodes"] == 300
    assert resumed.summary.run_dir == str(folder)
