"""One writer per run folder (issue 14, item 2): a real second process is refused, naming the
holder's pid; a lock left by a killed process is taken over; a clean run leaves no lock file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from qlearn.errors import QlearnError, RunFolderBusy
from qlearn.runs.folder import RunFolderLock, lock_path, open_for_writing

CHILDREN = Path(__file__).with_name("children.py")


def start_holder(folder: Path) -> subprocess.Popen:
    """A child process that holds `folder` open for writing until its stdin closes."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    child = subprocess.Popen([sys.executable, str(CHILDREN), "hold", str(folder)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = child.stdout.readline()
    assert line.strip() == "holding", child.stderr.read()
    return child


def test_a_second_process_is_refused_naming_the_holder_and_a_killed_holders_lock_is_taken_over(tmp_path):
    # The issue: an empty --out passed the existing-run check, so two trainings wrote one folder.
    folder = tmp_path / "X"
    folder.mkdir()
    holder = start_holder(folder)
    try:
        with pytest.raises(RunFolderBusy) as refused:
            with open_for_writing(folder, "Taxi-v4"):
                pytest.fail("a second writer got the folder")
        assert refused.value.holder_pid == holder.pid
        assert f"pid {holder.pid}" in str(refused.value) and str(folder) in str(refused.value)
        assert isinstance(refused.value, QlearnError)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
    # The killed holder's lock file is still there, with its pid in it: it must not matter.
    assert lock_path(folder).read_text().strip() == str(holder.pid)
    with open_for_writing(folder, "Taxi-v4") as write:
        assert write.path == folder
        assert lock_path(folder).read_text().strip() == str(os.getpid())
    assert not lock_path(folder).exists()  # a clean finish leaves nothing beside the run


def test_a_holder_that_finishes_lets_the_next_writer_in(tmp_path):
    folder = tmp_path / "Y"
    holder = start_holder(folder)
    holder.stdin.close()  # the holder leaves its block and exits normally
    assert holder.wait(10) == 0
    assert not lock_path(folder).exists()
    with RunFolderLock(folder):
        pass


def test_two_locks_in_one_process_exclude_each_other(tmp_path):
    with RunFolderLock(tmp_path / "Z"):
        with pytest.raises(RunFolderBusy, match=f"pid {os.getpid()}"):
            with RunFolderLock(tmp_path / "Z"):
                pass
    with RunFolderLock(tmp_path / "Z"):  # released on exit
        pass


def test_a_lock_file_removed_under_a_holder_is_not_trusted(tmp_path):
    """A winner of a lock on a file its holder just removed must take a fresh file instead."""
    import fcntl

    folder = tmp_path / "W"
    path = lock_path(folder)
    path.write_text("12345\n")
    stale = os.open(path, os.O_RDWR)
    fcntl.flock(stale, fcntl.LOCK_EX | fcntl.LOCK_NB)
    path.unlink()  # what a holder does just before it lets go
    try:
        with RunFolderLock(folder):  # would be refused if it looked at the removed file's lock
            assert path.read_text().strip() == str(os.getpid())
    finally:
        os.close(stale)


def test_the_lock_is_beside_the_folder_so_it_survives_a_swap(tmp_path):
    assert lock_path(tmp_path / "runs" / "X") == tmp_path / "runs" / ".X.lock"
