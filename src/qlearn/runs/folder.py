"""One writer per run folder, and `--overwrite` that keeps the old run until the new one is done.

The lock is an exclusive `flock` on a hidden file *beside* the folder, `<parent>/.<name>.lock`,
not inside it: the folder may not exist yet when the lock must be taken (nothing is written
before it), and an overwrite renames folders, so a lock inside would move away with the old run
while a second writer locks the new one. flock dies with its process, so a lock left by a killed
run is simply taken over; the pid written in the file is only for the message naming the holder
and never decides anything.

An overwrite trains into `X.partial-<pid>` and, once that run has finished, swaps it in:

    1. rename X -> X.old-<pid>     2. rename X.partial-<pid> -> X     3. remove X.old-<pid>

A crash after step 1 leaves no X but a complete partial and the old run side by side;
`recover_interrupted_swap` (run under the lock before anything else) finishes the swap then, and
removes what a crash left at any other moment (an unfinished partial, a half-removed old run,
temporary files of an interrupted atomic write). A new run that fails is removed and X is
untouched: a failing or killed overwrite keeps the old run and nothing else.

An overwrite that the run code stopped on Ctrl-C (the block returns, the new run.json not
"finished") keeps the old run too, and its partial is kept beside it as `X.partial` (a stable
name, see `kept_partial`) when it saved a checkpoint: `--resume X.partial` carries it on, under
X's lock, and swaps it in for X once it has finished. While `X.partial` waits there a new
`--overwrite` of X is refused (it would have to throw that saved work away).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import shutil
from pathlib import Path
from typing import Iterator

from qlearn.errors import QlearnError, RunFolderBusy
from qlearn.runs.storage import CHECKPOINT, storage_errors

RUN_RECORD = "run.json"
TUNE_RECORD = "tune.json"
PARTIAL, OLD = "partial", "old"
# When a folder is finished, by its record: a run's run.json says so, and a tuning writes its
# tune.json only once every trial is saved and ranked (so a readable one means done).
FINISHED = {RUN_RECORD: lambda record: record.get("status") == "finished",
            TUNE_RECORD: lambda record: record.get("kind") == "qlearn-tune"}


# -- the lock --------------------------------------------------------------------------------------
def lock_path(folder: Path) -> Path:
    """The lock file of `folder`: `<parent>/.<name>.lock` (it stays put when the folder is swapped)."""
    folder = Path(folder).absolute()
    return folder.with_name(f".{folder.name}.lock")


class RunFolderLock:
    """An exclusive lock on one run folder for as long as this process writes it.

    Use as a context manager: `with RunFolderLock(path): ...`. Entering raises `RunFolderBusy`
    (one sentence naming the holder's pid) when another open lock holds it, in this process or
    another; it never waits. Leaving removes the lock file, so a clean run leaves nothing behind.
    """

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.path = lock_path(self.folder)
        self._fd: int | None = None

    def __enter__(self) -> "RunFolderLock":
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_pid(fd)
                os.close(fd)
                raise RunFolderBusy(_busy_sentence(self.folder, holder), self.folder, holder) from None
            except BaseException:
                os.close(fd)
                raise
            # A holder removes the file before it lets go, so the lock just won may be on a
            # removed file that a third process no longer sees: hold it only if it is still the
            # file at `self.path`, else try again on the new one.
            if _same_file(fd, self.path):
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            self.path.unlink(missing_ok=True)  # before unlocking, see __enter__
            os.close(self._fd)
            self._fd = None


def _same_file(fd: int, path: Path) -> bool:
    try:
        on_disk = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (held.st_dev, held.st_ino) == (on_disk.st_dev, on_disk.st_ino)


def _read_pid(fd: int) -> int | None:
    """The pid the holder wrote (None if it has not written it yet or the text is not a pid)."""
    text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    return int(text) if text.isdigit() else None


def _busy_sentence(folder: Path, holder: int | None) -> str:
    who = "another qlearn process" if holder is None else f"another qlearn process (pid {holder})"
    return (f"{folder} is being written by {who}; wait for it to finish or stop it, "
            "or choose another --out.")


# -- leftovers of a crash --------------------------------------------------------------------------
def sibling(folder: Path, role: str, pid: int | None = None) -> Path:
    """`X.partial-<pid>` or `X.old-<pid>` beside the run folder X (pid: this process by default)."""
    folder = Path(folder)
    return folder.with_name(f"{folder.name}.{role}-{os.getpid() if pid is None else pid}")


def kept_partial(folder: Path) -> Path:
    """`X.partial`: the interrupted overwrite of the run folder X, kept to be resumed."""
    folder = Path(folder)
    return folder.with_name(f"{folder.name}.{PARTIAL}")


def partial_target(folder: Path) -> Path | None:
    """X for a kept partial `X.partial` (the run it replaces once resumed to the end), else None."""
    folder = Path(folder)
    suffix = f".{PARTIAL}"
    return folder.with_name(folder.name[:-len(suffix)]) if folder.name.endswith(suffix) and folder.name != suffix \
        else None


def siblings(folder: Path, role: str) -> dict[int, Path]:
    """The `X.<role>-<pid>` folders beside X, by pid."""
    folder = Path(folder)
    pattern = re.compile(re.escape(folder.name) + r"\." + role + r"-(\d+)")
    if not folder.parent.is_dir():
        return {}
    found = {}
    for path in folder.parent.iterdir():
        match = pattern.fullmatch(path.name)
        if match and path.is_dir():
            found[int(match.group(1))] = path
    return found


def recover_interrupted_swap(folder: Path) -> None:
    """Leave X whole after a crash at any moment of an overwrite (call it holding X's lock).

    X missing beside an `X.old-<pid>`: the crash came between the two renames, so that pid's
    partial run was finished; finish the swap (without a finished partial, put the old run back).
    Then every other `X.partial-<pid>` and old folder is a leftover: nobody else may write them
    while we hold the lock. A kept `X.partial` (an interrupted overwrite, resumable) is left alone.
    """
    folder = Path(folder)
    partials, olds = siblings(folder, PARTIAL), siblings(folder, OLD)
    kept = kept_partial(folder)
    if not folder.exists() and olds:
        paired = [pid for pid in olds if pid in partials and is_finished_run(partials[pid])]
        if paired:  # the new run was complete: finish its swap
            os.replace(partials.pop(max(paired)), folder)
        elif is_finished_run(kept):  # a resumed partial had finished: finish its swap
            os.replace(kept, folder)
        else:  # only the old run is left (its partial was moved away by hand): put it back
            os.replace(olds.pop(max(olds)), folder)
        _sync_folder(folder.parent)
    for leftover in [*partials.values(), *olds.values()]:
        shutil.rmtree(leftover, ignore_errors=True)
    if folder.is_dir():
        remove_stale_temporaries(folder)


def remove_stale_temporaries(folder: Path) -> None:
    """Remove the `.<name>.*.tmp` files an atomic write killed midway left (holding the lock)."""
    for path in Path(folder).glob(".*.tmp"):
        with contextlib.suppress(OSError):
            path.unlink()


def remove_if_empty(folder: Path) -> bool:
    """Remove `folder` if it holds nothing but stale temporaries; whether it is gone."""
    remove_stale_temporaries(folder)
    with contextlib.suppress(OSError):  # not empty (a tracker's log, say): leave it
        Path(folder).rmdir()
    return not Path(folder).exists()


def _sync_folder(folder: Path) -> None:
    """fsync a folder, so the renames in it survive a power cut (not possible everywhere)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


# -- opening a run folder for writing -------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class WriteFolder:
    """Where a run writes while it is made.

    Attributes:
        path: the folder to write now (the run folder, `X.partial-<pid>` under --overwrite, or a
            kept `X.partial` being resumed).
        target: the run folder the run ends up in (what to print and record).
        replacing: True while an overwrite writes a fresh partial beside the old run (a failure
            removes it; an interruption keeps it as `X.partial` if it saved a checkpoint).
        created: True when this call created `path` (a run that saved nothing may remove it).
        env_id: the run's env, for the resume command in messages.
    """

    path: Path
    target: Path
    replacing: bool
    created: bool
    env_id: str

    @property
    def resumable(self) -> Path:
        """The folder `--resume` carries this run on from after an interruption."""
        return kept_partial(self.target) if self.replacing or self.path != self.target else self.target

    def checkpoint_kept(self) -> bool:
        """Whether a checkpoint of this run will be on disk after a failure (an overwrite's is not)."""
        return not self.replacing and (self.path / CHECKPOINT).is_file()

    def storage_errors(self):
        """A context turning a full disk or an unwritable path while writing into one sentence."""
        return storage_errors(self.path, self.env_id, self.target if self.replacing else self.resumable,
                              self.replacing)


@contextlib.contextmanager
def open_for_writing(folder: Path, env_id: str, overwrite: bool = False,
                     resume: bool = False, record: str = RUN_RECORD) -> Iterator[WriteFolder]:
    """Lock the run folder `folder` and give the folder to write the run into.

    A new run writes `folder` itself (created here; an existing one must be empty). With
    `overwrite` and an existing run there, the new run writes `folder.partial-<pid>`, swapped in
    when the block ends with the new run finished (`is_finished_run`), removed when it raises or
    returns unfinished (the old run untouched). `record` is the file that makes the folder what
    it is, run.json for a training, tune.json for a tuning (`qlearn.tune`): --overwrite replaces
    only a folder that holds it.
    With `resume` the existing run folder is written in place; a kept partial `X.partial` is
    written in place under X's lock and swapped in for X once it has finished. A full disk or an
    unwritable path, while taking the lock, making the folder or writing inside the block, is a
    `StorageError` sentence naming the path and saying what is kept and how to go on. A new run folder made
    here that still holds nothing when the block raises is removed.
    """
    folder = Path(folder)
    with storage_errors(folder, env_id):
        _refuse_non_folder(folder)
    if resume and partial_target(folder) is not None and (folder / RUN_RECORD).is_file():
        with _resuming_partial(folder, env_id) as write:
            yield write
        return
    with storage_errors(folder, env_id), RunFolderLock(folder):
        recover_interrupted_swap(folder)
        if resume:
            if not (folder / RUN_RECORD).is_file():
                raise QlearnError(f"{folder} is not a qlearn run folder (it has no {RUN_RECORD}); "
                                  "see `qlearn runs` for runs to resume.")
            write = WriteFolder(folder, folder, replacing=False, created=False, env_id=env_id)
        elif _has_content(folder):
            if not overwrite:
                raise QlearnError(f"{folder} already exists and is not empty; choose another --out, pass "
                                  "--overwrite, or --resume it.")
            if not (folder / record).is_file():
                raise QlearnError(f"{folder} holds files but no {record}, so it is not a qlearn {_NOUNS[record]}; "
                                  f"--overwrite replaces only {_NOUNS[record]}s, so choose another --out "
                                  "(or remove that folder yourself).")
            if kept_partial(folder).exists():
                raise QlearnError(f"{kept_partial(folder)} holds an interrupted overwrite of {folder}; carry it on "
                                  f"with: qlearn train {env_id} --resume {kept_partial(folder)}, or remove it "
                                  "first to start the overwrite again.")
            # Translated outside `replacing`, so that the swap's own errors are sentences too.
            with storage_errors(folder, env_id, replacing=True), replacing(folder) as staging:
                yield WriteFolder(staging, folder, replacing=True, created=True, env_id=env_id)
            return
        else:
            created = not folder.exists()
            folder.mkdir(parents=True, exist_ok=True)
            write = WriteFolder(folder, folder, replacing=False, created=created, env_id=env_id)
        try:
            with write.storage_errors():
                yield write
        except BaseException:
            if write.created:  # a new run that failed before saving anything leaves no empty folder
                remove_if_empty(folder)
            raise


@contextlib.contextmanager
def replacing(folder: Path) -> Iterator[Path]:
    """A fresh `folder.partial-<pid>` to write a run into, swapped in for `folder` when the block
    ends with the new run finished (its run.json says so). When the block raises it is removed;
    when it returns unfinished (an interruption the run code handled) it is kept as
    `folder.partial` for `--resume` if it saved a checkpoint, else removed. Hold `folder`'s lock
    around it."""
    folder = Path(folder)
    staging = sibling(folder, PARTIAL)
    staging.mkdir(parents=True)
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if is_finished_run(staging):
        swap_in(staging, folder)
    elif (staging / CHECKPOINT).is_file() and not kept_partial(folder).exists():
        os.replace(staging, kept_partial(folder))
        _sync_folder(folder.parent)
    else:
        shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def _resuming_partial(partial: Path, env_id: str) -> Iterator[WriteFolder]:
    """Resume the kept partial `X.partial` in place, holding X's lock (one lock for a run and its
    partial), and swap it in for X once the block leaves it finished."""
    target = partial_target(partial)
    with storage_errors(partial, env_id, partial), RunFolderLock(target):
        recover_interrupted_swap(target)
        write = WriteFolder(partial, target, replacing=False, created=False, env_id=env_id)
        with write.storage_errors():
            yield write
        if is_finished_run(partial):
            with storage_errors(partial, env_id, partial):
                if target.exists():
                    swap_in(partial, target)
                else:  # the old run was removed by hand meanwhile: nothing to swap out
                    os.replace(partial, target)
                    _sync_folder(target.parent)


def is_finished_run(folder: Path) -> bool:
    """Whether `folder` holds a finished run or tuning: a readable record that says so (`FINISHED`)."""
    for name, finished in FINISHED.items():
        record = record_or_none(folder, name)
        if record is not None and finished(record):
            return True
    return False


def record_or_none(folder: Path, name: str = RUN_RECORD) -> dict | None:
    """`folder`'s run.json (or record `name`) as a dict, or None when it is missing or damaged in
    any way (for decisions that must not fail; `qlearn.runs.listing` says what is wrong)."""
    try:
        record = json.loads((Path(folder) / name).read_text())
    except (OSError, ValueError, RecursionError):
        return None
    return record if isinstance(record, dict) else None


def swap_in(staging: Path, folder: Path) -> None:
    """Put the finished run `staging` in `folder`'s place, then remove the old run."""
    old = sibling(folder, OLD)
    os.replace(folder, old)
    os.replace(staging, folder)
    _sync_folder(folder.parent)
    shutil.rmtree(old, ignore_errors=True)


_NOUNS = {RUN_RECORD: "run", TUNE_RECORD: "tuning"}


def _has_content(folder: Path) -> bool:
    return folder.is_dir() and any(folder.iterdir())


def _refuse_non_folder(folder: Path) -> None:
    if folder.exists() and not folder.is_dir():
        raise QlearnError(f"{folder} is a file, not a folder; give --out a folder path.")


def is_sibling_name(name: str) -> bool:
    """Whether a folder name is an overwrite's `X.partial-<pid>` or `X.old-<pid>` (not a run)."""
    return re.fullmatch(r".+\.(" + PARTIAL + "|" + OLD + r")-\d+", name) is not None
