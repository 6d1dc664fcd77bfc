"""A full disk or an unwritable --out is one sentence, and the last complete checkpoint survives
(issue 14, item 6), on a real 256 kB tmpfs (skipped where mounting is not allowed)."""

from __future__ import annotations

import errno
import json
import os
import subprocess
from pathlib import Path

import pytest

from qlearn.errors import QlearnError, StorageError
from qlearn.runs.folder import open_for_writing
from qlearn.runs.storage import CHECKPOINT, atomic_write, storage_sentence, write_checkpoint_first


def mount_tmpfs(where: Path, size: str = "256k", read_only: bool = False) -> None:
    where.mkdir()
    options = f"size={size}" + (",ro" if read_only else "")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip() or 'mount refused'})")


@pytest.fixture
def small_disk(tmp_path):
    disk = tmp_path / "disk"
    mount_tmpfs(disk)
    yield disk
    subprocess.run(["umount", str(disk)], check=False)


@pytest.fixture
def read_only_disk(tmp_path):
    disk = tmp_path / "ro"
    mount_tmpfs(disk, read_only=True)
    yield disk
    subprocess.run(["umount", str(disk)], check=False)


def write_bytes(path: Path, size: int) -> None:
    atomic_write(path, lambda f: f.write(os.urandom(size)), mode="wb")


def test_a_full_disk_keeps_the_last_complete_checkpoint_and_says_how_to_resume(small_disk):
    # The issue: a full disk gave a raw traceback and lost the finished training.
    folder = small_disk / "run"
    with pytest.raises(StorageError) as raised:
        with open_for_writing(folder, "CartPole-v1") as write:
            write_bytes(write.path / CHECKPOINT, 40_000)  # chunk 1's checkpoint fits
            (write.path / "run.json").write_text("{}")
            first = (write.path / CHECKPOINT).read_bytes()
            write_bytes(write.path / CHECKPOINT, 400_000)  # the finished run's does not
    error = raised.value
    assert (folder / CHECKPOINT).read_bytes() == first  # never truncated, never deleted
    assert [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] == []  # no half file takes the space
    assert error.errno == errno.ENOSPC and error.checkpoint_kept and error.path == folder / CHECKPOINT
    message = str(error)
    assert message.startswith(f"Could not write {folder / CHECKPOINT}: the disk is full")
    assert f"free space on {small_disk}" in message
    assert f"qlearn train CartPole-v1 --resume {folder}" in message and message.count(".") <= 6
    assert "\n" not in message


def test_the_checkpoint_is_written_before_the_other_files(small_disk):
    """A finished training whose metrics do not fit still has its whole final checkpoint."""
    folder = small_disk / "run"
    written = []

    def checkpoint():
        write_bytes(folder / CHECKPOINT, 60_000)
        written.append(CHECKPOINT)

    def metrics():
        write_bytes(folder / "metrics.csv", 500_000)
        written.append("metrics.csv")

    def record():
        atomic_write(folder / "run.json", lambda f: json.dump({"status": "finished"}, f))
        written.append("run.json")

    with pytest.raises(StorageError, match="last complete checkpoint is kept") as raised:
        with open_for_writing(folder, "Taxi-v4") as write:
            write_checkpoint_first(write.path, checkpoint, [metrics], record)
    assert written == [CHECKPOINT] and (folder / CHECKPOINT).stat().st_size == 60_000
    assert not (folder / "run.json").exists()  # never called finished with a file missing
    assert raised.value.path == folder / "metrics.csv"


def test_a_full_disk_before_the_first_checkpoint_says_nothing_was_saved(small_disk):
    with pytest.raises(StorageError, match="nothing of this run was saved yet: free space on .*, then start it again"):
        with open_for_writing(small_disk / "run", "Taxi-v4") as write:
            write_bytes(write.path / CHECKPOINT, 400_000)


def test_a_full_disk_during_an_overwrite_keeps_the_previous_run(small_disk):
    folder = small_disk / "run"
    folder.mkdir()
    (folder / "run.json").write_text(json.dumps({"kind": "qlearn-run", "status": "finished"}))
    write_bytes(folder / CHECKPOINT, 30_000)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    with pytest.raises(StorageError, match="still holds the previous run") as raised:
        with open_for_writing(folder, "Taxi-v4", overwrite=True) as write:
            write_bytes(write.path / CHECKPOINT, 400_000)
    assert not raised.value.checkpoint_kept
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert sorted(p.name for p in small_disk.iterdir()) == ["run"]  # partial and lock removed


def test_a_read_only_disk_is_one_sentence_before_anything_is_written(read_only_disk):
    with pytest.raises(StorageError) as raised:
        with open_for_writing(read_only_disk / "run", "Taxi-v4"):
            pytest.fail("a read-only disk gave a folder")
    assert raised.value.errno == errno.EROFS
    assert "its file system is read-only" in str(raised.value) and "choose an --out on a writable disk" in str(raised.value)
    assert "nothing of this run was saved yet" in str(raised.value)


@pytest.mark.parametrize("out", ["a-file/run", "a-file/deeper/run"])
def test_an_out_through_a_file_is_one_sentence(tmp_path, out):
    (tmp_path / "a-file").write_text("not a folder")
    with pytest.raises(StorageError) as raised:
        with open_for_writing(tmp_path / out, "Taxi-v4"):
            pytest.fail("a path through a file gave a folder")
    assert raised.value.errno in (errno.ENOTDIR, errno.EEXIST)
    assert "is a file, not a folder" in str(raised.value) or "a file stands where a folder is needed" in str(raised.value)
    assert (tmp_path / "a-file").read_text() == "not a folder"


def test_an_out_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "a-file").write_text("mine")
    with pytest.raises(QlearnError, match="is a file, not a folder"):
        with open_for_writing(tmp_path / "a-file", "Taxi-v4"):
            pass


def test_a_name_too_long_is_one_sentence(tmp_path):
    with pytest.raises(StorageError, match=r"its name is too long for the file system \(.*\); nothing of this run was saved yet: choose a shorter --out"):
        with open_for_writing(tmp_path / ("r" * 300), "Taxi-v4"):
            pass


@pytest.mark.parametrize("code, words", [(errno.EACCES, "you may not write there"),
                                         (errno.EPERM, "you may not write there"),
                                         (errno.EDQUOT, "your disk quota is used up")])
def test_permission_and_quota_sentences(tmp_path, code, words):
    """As root (these tests' usual user) no folder refuses permission, so the OS error is made here."""
    error = OSError(code, os.strerror(code), str(tmp_path / "run" / CHECKPOINT))
    sentence = storage_sentence(error, Path(error.filename), "Taxi-v4", tmp_path / "run", True, False)
    assert sentence.startswith(f"Could not write {error.filename}: {words} ({os.strerror(code)}); ")
    assert sentence.endswith(f"then carry on with: qlearn train Taxi-v4 --resume {tmp_path / 'run'}")


def test_other_os_errors_are_not_dressed_as_storage_errors(tmp_path):
    with pytest.raises(ConnectionResetError):
        with open_for_writing(tmp_path / "run", "Taxi-v4"):
            raise ConnectionResetError(errno.ECONNRESET, "Connection reset by peer")
