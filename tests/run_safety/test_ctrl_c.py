"""Ctrl-C is honest at every moment (issue 14, item 7): repeated SIGINTs sent to a real process
that runs a fake job never crash it, and what it prints matches what is on disk."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from qlearn.interrupts import CtrlC, settle_interrupted
from qlearn.runs.folder import WriteFolder, lock_path
from qlearn.runs.storage import CHECKPOINT

CHILDREN = Path(__file__).with_name("children.py")


def start_job(folder: Path, compile_seconds: float, save_seconds: float, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    return subprocess.Popen([sys.executable, str(CHILDREN), "job", str(folder), str(compile_seconds),
                             str(save_seconds), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def wait_for(child: subprocess.Popen, line: str) -> list[str]:
    seen = []
    while True:
        text = child.stdout.readline()
        assert text, f"the job ended before printing {line!r}: {child.stderr.read()}"
        seen.append(text.strip())
        if text.strip() == line:
            return seen


def press(child: subprocess.Popen, times: int, gap: float = 0.05) -> None:
    for _ in range(times):
        child.send_signal(signal.SIGINT)
        time.sleep(gap)


def finish(child: subprocess.Popen) -> tuple[list[str], str]:
    out, err = child.communicate(timeout=30)
    assert child.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    return [line for line in out.splitlines() if line], err


def last_chunk(*outputs: list[str]) -> int:
    """The last chunk the job said it finished."""
    return max(int(line.split()[1]) for lines in outputs for line in lines if line.startswith("chunk "))


def saved_chunks(folder: Path) -> int:
    return int((folder / CHECKPOINT).read_bytes().split()[1])


def test_repeated_ctrl_c_during_compile_says_nothing_was_saved_and_removes_the_empty_folder(tmp_path):
    # The issue: two quick Ctrl-Cs while compiling printed "every finished chunk is saved" over an empty folder.
    folder = tmp_path / "run"
    child = start_job(folder, compile_seconds=5, save_seconds=0.2)
    wait_for(child, "compiling")
    press(child, 6)
    _, err = finish(child)
    assert "nothing was saved yet" in err and "start again" in err and "every finished chunk" not in err
    assert not folder.exists() and not lock_path(folder).exists()


def test_one_ctrl_c_stops_after_the_running_chunk_and_keeps_it(tmp_path):
    folder = tmp_path / "run"
    child = start_job(folder, compile_seconds=0, save_seconds=0)
    seen = wait_for(child, "chunk 3")
    press(child, 1)
    out, err = finish(child)
    last = last_chunk(seen, out)  # the chunk it was running when asked finished, then it stopped
    assert last in (3, 4) and saved_chunks(folder) == last
    assert "Stopping after the running chunk" in err
    assert f"every finished chunk is saved ({100 * last:,} env steps in {folder})" in err
    assert f"--resume {folder}" in err


def test_ctrl_c_pressed_again_and_again_while_saving_is_ignored(tmp_path):
    folder = tmp_path / "run"
    child = start_job(folder, compile_seconds=0, save_seconds=1.0)
    seen = wait_for(child, "chunk 2")
    press(child, 2, gap=0.0)  # the second stops at once
    time.sleep(0.2)
    press(child, 8)  # all during the slow save
    out, err = finish(child)
    assert saved_chunks(folder) == last_chunk(seen, out) and "every finished chunk is saved" in err
    assert err.count("Saving what is done; please wait.") == 1


def finished_run(folder: Path) -> str:
    """A finished run's run.json in `folder` (what an overwrite must keep); its text."""
    folder.mkdir()
    record = json.dumps({"kind": "qlearn-run", "status": "finished", "env_steps": 1})
    (folder / "run.json").write_text(record)
    return record


def test_an_interrupted_overwrite_keeps_the_previous_run_and_the_partial_to_resume(tmp_path):
    # The issue: Ctrl-C during --overwrite left nothing to resume; now the old run stays in place
    # and the new run's finished chunks wait beside it in run.partial, named with the command.
    folder = tmp_path / "run"
    record = finished_run(folder)
    child = start_job(folder, 0, 0, "overwrite")
    seen = wait_for(child, "chunk 2")
    press(child, 1)
    out, err = finish(child)
    partial = tmp_path / "run.partial"
    assert (folder / "run.json").read_text() == record and sorted(p.name for p in tmp_path.iterdir()) == ["run",
                                                                                                       "run.partial"]
    assert saved_chunks(partial) == last_chunk(seen, out)
    assert f"{folder} still holds the previous run" in err and f"kept in {partial}" in err
    assert f"qlearn train Fake-v0 --resume {partial}" in err


def test_an_overwrite_interrupted_before_its_first_chunk_discards_the_new_run(tmp_path):
    folder = tmp_path / "run"
    record = finished_run(folder)
    child = start_job(folder, 5, 0, "overwrite")
    wait_for(child, "compiling")
    press(child, 2)
    _, err = finish(child)
    assert f"the new run was discarded and {folder} still holds the previous run" in err
    assert (folder / "run.json").read_text() == record and sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_the_handler_is_put_back_and_a_request_is_seen_between_chunks():
    before = signal.getsignal(signal.SIGINT)
    notes = []
    with CtrlC(write=notes.append) as ctrl_c:
        assert signal.getsignal(signal.SIGINT) != before
        ctrl_c.stop_if_requested()  # nothing pressed: carries on
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # the handler runs at the next bytecode boundary
        assert ctrl_c.stop_requested and notes == ["Stopping after the running chunk; press Ctrl-C again to stop at once.\n"]
        with pytest.raises(KeyboardInterrupt):
            ctrl_c.stop_if_requested()
    assert signal.getsignal(signal.SIGINT) == before


class RaisesWhenCollected:
    def __init__(self, error: BaseException):
        self.error = error

    def __del__(self):
        raise self.error


def test_a_press_landing_where_python_cannot_raise_is_dropped_quietly(monkeypatch):
    # The second press's KeyboardInterrupt once landed in JAX's gc callback during a compile, and
    # Python printed "Exception ignored ... Traceback" over the command's quiet exit.
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda unraisable: seen.append(type(unraisable.exc_value)))
    with CtrlC(write=lambda _: None) as ctrl_c:
        RaisesWhenCollected(KeyboardInterrupt())  # __del__ raises where nothing can catch it
        RaisesWhenCollected(ValueError("a real bug"))
        ctrl_c.presses = 2  # the press is still counted: the run stops at the chunk's end
    assert seen == [ValueError]  # other errors still reach the hook that was there
    RaisesWhenCollected(KeyboardInterrupt())
    assert seen == [ValueError, KeyboardInterrupt]  # and it is put back after the run


@pytest.mark.parametrize("created, extra, removed", [(True, None, True), (False, None, False),
                                                     (True, "events.tb", False)])
def test_a_folder_with_nothing_saved_is_removed_only_if_this_run_made_it_and_it_is_empty(tmp_path, created, extra, removed):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / ".checkpoint.npz.x1.tmp").write_bytes(b"half")
    if extra:
        (folder / extra).write_text("a tracker's log")
    message = settle_interrupted(WriteFolder(folder, folder, replacing=False, created=created, env_id="Taxi-v4"))
    assert folder.exists() != removed
    assert ("was removed" in message) == removed and "nothing was saved yet" in message
