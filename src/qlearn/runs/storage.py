"""Writing a run safely: atomic files, and a full disk or an unwritable path as one sentence.

The policy that keeps a training that finished in memory:

- every file is written atomically (a temporary file beside it, then a rename), so a write that
  fails for want of space leaves the previous version whole: the last complete checkpoint is
  never deleted or truncated;
- the checkpoint is written first, before evaluating and before the other files: it alone
  lets `--resume` finish the run, and the other files are made again from it;
- the first storage error stops the run (carrying on in memory would risk more than the chunks
  since the last checkpoint), and the sentence names the path, what went wrong, where to free
  space and how to resume.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from qlearn.errors import StorageError

CHECKPOINT = "checkpoint.npz"

# errno -> (what went wrong, what to do). The remedies say where to act; the resume clause is added.
REASONS = {
    errno.ENOSPC: ("the disk is full", "free space on {mount} ({free} free now)"),
    errno.EDQUOT: ("your disk quota is used up", "free space within your quota on {mount}"),
    errno.EACCES: ("you may not write there", "choose an --out you can write to, or change the folder's permissions"),
    errno.EPERM: ("you may not write there", "choose an --out you can write to, or change the folder's permissions"),
    errno.EROFS: ("its file system is read-only", "choose an --out on a writable disk"),
    errno.ENOTDIR: ("a part of its path is a file, not a folder", "choose an --out whose parents are folders"),
    errno.EEXIST: ("a file stands where a folder is needed", "choose an --out whose parents are folders"),
    errno.ENAMETOOLONG: ("its name is too long for the file system", "choose a shorter --out"),
    errno.EIO: ("the disk reported an input/output error", "check the disk, or choose an --out on another one"),
}


def is_storage_error(error: BaseException) -> bool:
    """Whether `error` is an OSError of space, permission or path (see REASONS)."""
    return isinstance(error, OSError) and error.errno in REASONS


def atomic_write(path: Path, write: Callable[[Any], None], mode: str = "w") -> None:
    """Write `path` through a temporary file in the same folder and a rename.

    A failure at any point (a full disk included) removes the temporary file and leaves the
    previous `path` as it was; an OSError that did not name a file is given `path` as its filename.
    """
    path = Path(path)
    try:
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as error:
        raise _with_filename(error, path) from None
    try:
        with os.fdopen(handle, mode) as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        raise _with_filename(error, path) from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _with_filename(error: OSError, path: Path) -> OSError:
    if error.filename is None:
        return type(error)(error.errno, error.strerror, str(path))
    return error


def write_checkpoint_first(folder: Path, write_checkpoint: Callable[[], None],
                           write_others: Sequence[Callable[[], None]], write_record: Callable[[], None]) -> None:
    """Save a finished run in the order that keeps the most: checkpoint, other files, run.json.

    A failure stops at once and propagates (wrap the call in `storage_errors`): when the
    checkpoint itself fails, the previous checkpoint is still whole; when a later file fails,
    the new checkpoint already holds the whole training. run.json, whose status says "finished",
    comes last, so a run is never called finished with a file missing.
    """
    write_checkpoint()
    for write in write_others:
        write()
    write_record()


@contextlib.contextmanager
def storage_errors(folder: Path, env_id: str, target: Path | None = None, replacing: bool = False) -> Iterator[None]:
    """Turn a storage OSError raised inside into a `StorageError` of one sentence.

    Args:
        folder: the folder being written (an overwrite's partial folder included).
        env_id: the env of the run, for the resume command.
        target: the run folder the user named (default `folder`), for the resume command.
        replacing: the run is an overwrite beside an old run (which survives, the new one does not).
    """
    try:
        yield
    except OSError as error:
        if not is_storage_error(error):
            raise
        raise storage_error(error, Path(folder), env_id, Path(target or folder), replacing) from None


def storage_error(error: OSError, folder: Path, env_id: str, target: Path, replacing: bool) -> StorageError:
    """The StorageError for `error`, its sentence chosen by what is on disk now."""
    path = Path(error.filename) if error.filename else folder
    kept = not replacing and os.path.isfile(folder / CHECKPOINT)  # os.path: a name too long is "no"
    return StorageError(storage_sentence(error, path, env_id, target, kept, replacing), path, error.errno, kept)


def storage_sentence(error: OSError, path: Path, env_id: str, target: Path, checkpoint_kept: bool,
                     replacing: bool) -> str:
    """"Could not write P: what went wrong (the OS's words); what is kept: what to do, then how to go on"."""
    reason, remedy = REASONS.get(error.errno, ("the disk refused it", "check the disk"))
    remedy = remedy.format(mount=mount_point(path), free=_free_space(path))
    if replacing:
        return (f"Could not write {path}: {reason} ({error.strerror}); {target} still holds the previous run "
                f"(the new one was discarded): {remedy}, then run the training again.")
    if checkpoint_kept:
        return (f"Could not write {path}: {reason} ({error.strerror}); the last complete checkpoint is kept: "
                f"{remedy}, then carry on with: qlearn train {env_id} --resume {target}")
    return (f"Could not write {path}: {reason} ({error.strerror}); nothing of this run was saved yet: "
            f"{remedy}, then start it again.")


def mount_point(path: Path) -> Path:
    """The mount point of the file system that holds `path` (or would, for a path not made yet)."""
    current = _existing_ancestor(path)
    while not os.path.ismount(current) and current != current.parent:
        current = current.parent
    return current


def _existing_ancestor(path: Path) -> Path:
    current = Path(os.path.abspath(path))
    while not os.path.exists(current) and current != current.parent:  # os.path: any OSError is "no"
        current = current.parent
    return current


def _free_space(path: Path) -> str:
    try:
        free = float(shutil.disk_usage(_existing_ancestor(path)).free)
    except OSError:
        return "unknown space"
    units = ("bytes", "kB", "MB", "GB", "TB")
    power = 0
    while free >= 1000 and power < len(units) - 1:
        free, power = free / 1000, power + 1
    return f"{free:,.0f} bytes" if power == 0 else f"{free:,.1f} {units[power]}"
