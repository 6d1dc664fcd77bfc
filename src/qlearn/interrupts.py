"""Ctrl-C during a run: stop cleanly, never crash on repeated presses, and say what is on disk.

The first Ctrl-C asks the run to stop after the chunk it is running (a KeyboardInterrupt raised at
a random point can land inside JAX, which swallows it in its callbacks or, during compilation,
may not survive it); the second stops at once; further presses, and any press while the run
saves, are ignored with a note, so the saving code cannot be cut short. What is printed at the
end is read from the run folder, not assumed: a checkpoint there means "every finished chunk is
saved, --resume"; none means nothing was saved yet (a folder this run created is then removed).

Before a run takes Ctrl-C over, the `qlearn` command is importing, parsing and building its
config, and has written nothing: `exit_quietly_until_writing` (the command's first act) makes a
press then end the process at once with the sentence `NOTHING_WRITTEN` and status 130, instead of
a KeyboardInterrupt that Python prints as a traceback, Typer turns into a silent exit, or JAX's
callbacks swallow (the run then went on as if nothing was pressed). Whatever may write files
first calls `files_may_be_written`, which hands presses back to Python's own handling.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Callable, Iterator

from qlearn.runs.folder import WriteFolder, record_or_none, remove_if_empty
from qlearn.runs.storage import CHECKPOINT

FIRST_PRESS = "Stopping after the running chunk; press Ctrl-C again to stop at once.\n"
IGNORED_PRESS = "Saving what is done; please wait.\n"
NOTHING_WRITTEN = "Interrupted before qlearn had written anything; nothing was saved.\n"
INTERRUPTED_STATUS = 130  # 128 + SIGINT, what a shell reports for a process Ctrl-C ended


def _to_stderr(text: str) -> None:
    # os.write, not print: a signal handler may run in the middle of another print.
    with contextlib.suppress(OSError):
        os.write(2, text.encode())


def _exit_nothing_written(signum, frame) -> None:
    # os._exit: nothing is on disk to clean up or flush, and no exception can be swallowed or printed.
    _to_stderr(NOTHING_WRITTEN)
    os._exit(INTERRUPTED_STATUS)


def exit_quietly_until_writing() -> None:
    """Make Ctrl-C end the process with `NOTHING_WRITTEN` until something may write (the
    `qlearn` command's first act; main thread only). Not for library use: it ends the process."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _exit_nothing_written)


def quiet_until_writing() -> bool:
    """Whether Ctrl-C still ends the process saying nothing was written."""
    return signal.getsignal(signal.SIGINT) is _exit_nothing_written


def files_may_be_written() -> None:
    """From here on files may be written: give Ctrl-C back to Python (KeyboardInterrupt) if
    `exit_quietly_until_writing` had it (a no-op otherwise, so library code may call it)."""
    if quiet_until_writing() and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)


class CtrlC:
    """SIGINT handling for the duration of a run (a context manager; main thread only, else inert).

    Attributes:
        presses: Ctrl-C presses so far. stop_requested: True after the first.

    Call `stop_if_requested()` between chunks (it raises KeyboardInterrupt after a first press),
    and save inside `with ctrl_c.saving():` so that presses cannot interrupt the save.

    Args:
        exiting: the process ends soon after the run (the `qlearn` command): once a stop has
            begun, presses stay ignored after the block too, so the message and the exit that
            follow cannot be cut short (a restored default handler would die with a traceback);
            so they do when the previous handler said nothing was written (the run may have
            written since, and the command only reports and exits). False (for library calls)
            puts the previous handler back in any case.
    """

    def __init__(self, write: Callable[[str], None] = _to_stderr, exiting: bool = False):
        self.presses, self.exiting = 0, exiting
        self._write, self._saving, self._noted, self._previous = write, False, False, None
        self._previous_hook = None

    @property
    def stop_requested(self) -> bool:
        return self.presses > 0

    def __enter__(self) -> "CtrlC":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._on_press)
            self._previous_hook, sys.unraisablehook = sys.unraisablehook, self._unraisable
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            stale = self._previous is _exit_nothing_written  # files may have been written since
            ignoring = self.exiting and (self.stop_requested or stale)
            previous = signal.default_int_handler if stale else self._previous
            signal.signal(signal.SIGINT, signal.SIG_IGN if ignoring else previous)
            self._previous = None
        if self._previous_hook is not None:
            sys.unraisablehook, self._previous_hook = self._previous_hook, None

    def _unraisable(self, unraisable) -> None:
        # A press's KeyboardInterrupt can land in a callback Python cannot raise from (JAX's
        # `_xla_gc_callback` during a compile), which would print "Exception ignored ... Traceback".
        # The press is already counted, so the run still stops at the chunk's end: drop it quietly.
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            return
        self._previous_hook(unraisable)

    def _on_press(self, signum, frame) -> None:
        self.presses += 1
        if self._saving or self.presses > 2:  # the second press already stopped the run
            if not self._noted:
                self._noted = True
                self._write(IGNORED_PRESS)
            return
        if self.presses == 1:
            self._write(FIRST_PRESS)
            return
        self._saving = True  # from here the run only winds down: ignore what follows
        raise KeyboardInterrupt

    def stop_if_requested(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed (call it at the end of a chunk)."""
        if self.stop_requested:
            self._saving = True
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def saving(self) -> Iterator[None]:
        """A block no Ctrl-C can interrupt (presses are noted and ignored)."""
        before, self._saving = self._saving, True
        try:
            yield
        finally:
            self._saving = before


def settle_interrupted(write: WriteFolder) -> str:
    """What to tell the user after an interrupted run, read from its folder (call under its lock).

    A folder this run created that holds nothing is removed (it would only pass for a run). An
    overwrite's partial with a checkpoint is kept as `X.partial` (`qlearn.runs.folder.replacing`
    moves it there as the block ends), beside the old run it has not replaced.
    """
    folder = write.path
    has_checkpoint = (folder / CHECKPOINT).is_file()
    if write.replacing and not has_checkpoint:
        return f"Interrupted; the new run was discarded and {write.target} still holds the previous run."
    if write.replacing or (write.path != write.target and has_checkpoint):
        steps = _saved_env_steps(folder)
        held = "" if steps is None else f" ({steps:,} env steps)"
        return (f"Interrupted; {write.target} still holds the previous run, and the new run's finished chunks"
                f"{held} are kept in {write.resumable}, which replaces it once finished; carry on with: "
                f"qlearn train {write.env_id} --resume {write.resumable}")
    if write.checkpoint_kept():
        steps = _saved_env_steps(folder)
        held = "" if steps is None else f" ({steps:,} env steps in {folder})"
        return (f"Interrupted; every finished chunk is saved{held}. Carry on with: "
                f"qlearn train {write.env_id} --resume {write.resumable}")
    if write.created and folder.is_dir():
        remove_if_empty(folder)
    if not folder.exists():
        return f"Interrupted before the first chunk finished; nothing was saved yet, so {folder} was removed; start again."
    return f"Interrupted before the first chunk finished; nothing was saved yet in {folder}; start again."


def _saved_env_steps(folder: Path) -> int | None:
    """env_steps of run.json, when it is readable (it is only for the message)."""
    steps = (record_or_none(folder) or {}).get("env_steps")
    return steps if isinstance(steps, int) and not isinstance(steps, bool) else None
