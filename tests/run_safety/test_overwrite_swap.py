"""--overwrite keeps the old run until the new one has finished (issue 14, item 2): a failing new
run leaves the old one byte for byte, and a crash at every step of the swap leaves a whole run."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from qlearn.runs import folder as run_folder
from qlearn.errors import QlearnError
from qlearn.runs.folder import kept_partial, lock_path, open_for_writing, recover_interrupted_swap, sibling


def write_run(folder: Path, marker: str, status: str = "finished") -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run.json").write_text(json.dumps({"kind": "qlearn-run", "status": status, "marker": marker}))
    (folder / "qtable.npy").write_bytes(os.urandom(2048))
    (folder / "tb").mkdir(exist_ok=True)
    (folder / "tb" / "events").write_text(marker)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name != folder.name)


@pytest.mark.parametrize("failure", [RuntimeError("out of memory"), KeyboardInterrupt(), SystemExit(2)])
def test_a_failing_new_run_keeps_the_old_run_byte_for_byte(tmp_path, failure):
    # The issue: --overwrite deleted the old run's files before the new run had succeeded.
    folder = tmp_path / "X"
    write_run(folder, "old")
    before = snapshot(folder)
    with pytest.raises(type(failure)):
        with open_for_writing(folder, "Taxi-v4", overwrite=True) as write:
            assert write.path != folder and write.target == folder and write.replacing
            write_run(write.path, "new", status="running")
            raise failure
    assert snapshot(folder) == before
    assert leftovers(folder) == []  # the partial folder and the lock are gone


def test_a_new_run_that_returns_unfinished_is_not_swapped_in(tmp_path):
    """A Ctrl-C the run code handled ends the block normally: the half-done run must not win."""
    folder = tmp_path / "X"
    write_run(folder, "old")
    before = snapshot(folder)
    with open_for_writing(folder, "Taxi-v4", overwrite=True) as write:
        write_run(write.path, "new", status="running")
    assert snapshot(folder) == before and leftovers(folder) == []


def test_a_finished_new_run_replaces_the_old_one_whole(tmp_path):
    folder = tmp_path / "X"
    write_run(folder, "old")
    (folder / "only-in-old.txt").write_text("old")
    with open_for_writing(folder, "Taxi-v4", overwrite=True) as write:
        write_run(write.path, "new")
        expected = snapshot(write.path)
    assert snapshot(folder) == expected and leftovers(folder) == []


def test_overwrite_refuses_a_folder_that_is_not_a_run_and_needs_asking(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("precious")
    with pytest.raises(QlearnError, match="not a qlearn run"):
        with open_for_writing(folder, "Taxi-v4", overwrite=True):
            pass
    write_run(tmp_path / "X", "old")
    with pytest.raises(QlearnError, match="--overwrite"):
        with open_for_writing(tmp_path / "X", "Taxi-v4"):
            pass
    assert (folder / "thesis.tex").read_text() == "precious"


class Crash(BaseException):
    """The process dying at this point (nothing after it runs, no cleanup either)."""


@pytest.mark.parametrize("crash_at", ["rename old away", "rename new in", "remove old"])
def test_a_crash_at_each_step_of_the_swap_leaves_a_whole_run_after_the_next_call(tmp_path, monkeypatch, crash_at):
    folder = tmp_path / "X"
    write_run(folder, "old")
    old = snapshot(folder)
    real_replace, real_rmtree = os.replace, run_folder.shutil.rmtree
    calls = []

    def replace(source, destination):
        calls.append("rename old away" if Path(destination).name.startswith("X.old") else "rename new in")
        if calls[-1] == crash_at:
            raise Crash
        real_replace(source, destination)

    def rmtree(path, ignore_errors=False):
        if Path(path).name.startswith("X.old") and crash_at == "remove old":
            real_rmtree(Path(path) / "tb")  # die halfway through removing it
            raise Crash
        real_rmtree(path, ignore_errors=ignore_errors)

    monkeypatch.setattr(run_folder.os, "replace", replace)
    monkeypatch.setattr(run_folder.shutil, "rmtree", rmtree)
    with pytest.raises(Crash):
        with open_for_writing(folder, "Taxi-v4", overwrite=True) as write:
            write_run(write.path, "new")
            new = snapshot(write.path)
    monkeypatch.undo()
    lock_path(folder).unlink(missing_ok=True)  # the dead process's flock is gone with it
    # The next call (any call: here a resume) puts things right before it writes.
    with open_for_writing(folder, "Taxi-v4", resume=True):
        pass
    assert snapshot(folder) == (old if crash_at == "rename old away" else new)
    assert leftovers(folder) == []


def test_recovery_removes_leftovers_of_crashed_trainings_and_stale_temporaries(tmp_path):
    folder = tmp_path / "X"
    write_run(folder, "current")
    before = snapshot(folder)
    write_run(sibling(folder, "partial", pid=4242), "crashed mid-training", status="running")
    write_run(sibling(folder, "old", pid=77), "crashed while removing the old run")
    (folder / ".checkpoint.npz.abc123.tmp").write_bytes(b"half a checkpoint")
    recover_interrupted_swap(folder)
    assert snapshot(folder) == before and leftovers(folder) == []


def test_recovery_puts_the_old_run_back_when_the_new_one_is_not_finished(tmp_path):
    folder = tmp_path / "X"
    write_run(sibling(folder, "old", pid=9), "old")
    old = snapshot(sibling(folder, "old", pid=9))
    write_run(sibling(folder, "partial", pid=9), "new", status="running")
    recover_interrupted_swap(folder)
    assert snapshot(folder) == old and leftovers(folder) == []


def test_a_new_run_that_fails_before_saving_leaves_no_empty_folder_but_keeps_a_saved_one(tmp_path):
    with pytest.raises(RuntimeError):
        with open_for_writing(tmp_path / "new", "Taxi-v4") as write:
            (write.path / ".checkpoint.npz.x.tmp").write_bytes(b"half")  # killed mid-write
            raise RuntimeError("diverged in the first chunk")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    with pytest.raises(RuntimeError):
        with open_for_writing(tmp_path / "saved", "Taxi-v4") as write:
            (write.path / "checkpoint.npz").write_bytes(b"chunk 1")
            raise RuntimeError("diverged in the second chunk")
    assert (tmp_path / "saved" / "checkpoint.npz").read_bytes() == b"chunk 1"
    (tmp_path / "empty-before").mkdir()
    with pytest.raises(RuntimeError):
        with open_for_writing(tmp_path / "empty-before", "Taxi-v4"):
            raise RuntimeError
    assert (tmp_path / "empty-before").is_dir()  # the user's own (empty) folder is not ours to remove


# -- an interrupted overwrite (issue 17, item 6.9): kept beside the old run, resumed, swapped in --------
def interrupted_overwrite(folder: Path) -> dict[str, bytes]:
    """Overwrite `folder` with a run that saved a checkpoint and was stopped (the block returns
    unfinished, as the run code does after Ctrl-C); the partial's files."""
    with open_for_writing(folder, "Taxi-v4", overwrite=True) as write:
        write_run(write.path, "new", status="running")
        (write.path / "checkpoint.npz").write_bytes(b"chunk 3")
        assert write.resumable == kept_partial(folder)
        return snapshot(write.path)


def test_an_interrupted_overwrite_keeps_the_old_run_and_the_partial_beside_it(tmp_path):
    # The issue: an interrupted overwrite left nothing to resume (or the partial run in X's place).
    folder = tmp_path / "X"
    write_run(folder, "old")
    old = snapshot(folder)
    partial = interrupted_overwrite(folder)
    assert snapshot(folder) == old and snapshot(kept_partial(folder)) == partial
    assert leftovers(folder) == ["X.partial"]
    with pytest.raises(QlearnError, match=r"X\.partial holds an interrupted overwrite of .*--resume .*X\.partial"):
        with open_for_writing(folder, "Taxi-v4", overwrite=True):
            pass
    assert snapshot(kept_partial(folder)) == partial  # the refusal threw nothing away


def test_resuming_the_kept_partial_writes_it_in_place_and_swaps_it_in_once_finished(tmp_path):
    folder = tmp_path / "X"
    write_run(folder, "old")
    old = snapshot(folder)
    interrupted_overwrite(folder)
    with open_for_writing(kept_partial(folder), "Taxi-v4", resume=True) as write:  # stopped again
        assert (write.path, write.target, write.replacing) == (kept_partial(folder), folder, False)
        assert lock_path(folder).exists() and not lock_path(write.path).exists()  # X's one lock
        assert write.resumable == kept_partial(folder)
    assert snapshot(folder) == old and leftovers(folder) == ["X.partial"]
    with open_for_writing(kept_partial(folder), "Taxi-v4", resume=True) as write:
        write_run(write.path, "new, finished")
        new = snapshot(write.path)
    assert snapshot(folder) == new and leftovers(folder) == []


def test_recovery_finishes_the_swap_of_a_resumed_partial(tmp_path):
    folder = tmp_path / "X"
    write_run(sibling(folder, "old", pid=9), "old")
    write_run(kept_partial(folder), "new")  # finished; the crash came between the two renames
    new = snapshot(kept_partial(folder))
    recover_interrupted_swap(folder)
    assert snapshot(folder) == new and leftovers(folder) == []
