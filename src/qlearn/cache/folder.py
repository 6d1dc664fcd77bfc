"""Where qlearn keeps what it computes once, and how to inspect or empty it. Imports no JAX.

The cache folder is `$QLEARN_CACHE_DIR`, else `$XDG_CACHE_HOME/qlearn`, else `~/.cache/qlearn`.
It holds three kinds of entries, each in its own subfolder:

- `xla/`: JAX's persistent compilation cache (one `<key>-cache` file per compiled program);
- `programs/`: qlearn's programs as serialised `jax.export` artifacts (`<name>-<key>.jaxexport`,
  `qlearn.cache.programs`), so a warm run neither traces nor lowers them;
- `values/`: per-env values computed once, such as the optimum by value iteration (`.npz`).

`QLEARN_NO_CACHE=1` turns them all off: nothing is read from or written to the folder.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, BinaryIO, Callable

DIR_VARIABLE = "QLEARN_CACHE_DIR"
OFF_VARIABLE = "QLEARN_NO_CACHE"
# A JAX cache folder the user chose for JAX itself; when set, JAX's compiled programs go there.
JAX_DIR_VARIABLE = "JAX_COMPILATION_CACHE_DIR"
COMPILED_SUBDIR = "xla"
PROGRAMS_SUBDIR = "programs"
VALUES_SUBDIR = "values"
# Files qlearn or JAX write in the subfolders; `clear` removes these and nothing else.
COMPILED_SUFFIXES = ("-cache", "-atime")
PROGRAMS_SUFFIX = ".jaxexport"
VALUES_SUFFIX = ".npz"
TEMP_PREFIX = ".tmp-"
JAX_LOCK_FILE = ".lockfile"
_OFF_WORDS = ("", "0", "false", "no", "off")


def enabled() -> bool:
    """False when `QLEARN_NO_CACHE` is set to anything but 0/false/no/off."""
    return os.environ.get(OFF_VARIABLE, "").strip().lower() in _OFF_WORDS


def cache_dir() -> Path:
    """The cache folder: `$QLEARN_CACHE_DIR`, else `$XDG_CACHE_HOME/qlearn`, else `~/.cache/qlearn`."""
    explicit = os.environ.get(DIR_VARIABLE, "").strip()
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "qlearn"


def compiled_dir() -> Path:
    """The subfolder for JAX's compiled programs."""
    return cache_dir() / COMPILED_SUBDIR


def programs_dir() -> Path:
    """The subfolder for serialised programs (`qlearn.cache.programs`)."""
    return cache_dir() / PROGRAMS_SUBDIR


def values_dir() -> Path:
    """The subfolder for per-env values (`qlearn.cache.values`)."""
    return cache_dir() / VALUES_SUBDIR


def write_atomically(target: Path, write: Callable[[BinaryIO], None]) -> None:
    """Fill `target` by `write(file)` on a temporary file in its folder, then rename it into place.

    `os.replace` is atomic, so a reader sees no file or the whole file, never a part, and of two
    writers the last rename wins with a whole file. A temporary file that `clear` removed meanwhile
    means nothing is stored (the entry is computed again next time).
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=TEMP_PREFIX, suffix=".part")
    try:
        with os.fdopen(handle, "wb") as out:
            write(out)
        os.replace(temporary, target)
    except FileNotFoundError:
        pass
    finally:
        Path(temporary).unlink(missing_ok=True)


def _is_compiled_entry(path: Path) -> bool:
    return path.name.endswith("-cache") and not path.name.startswith(TEMP_PREFIX)


def _is_program_entry(path: Path) -> bool:
    return path.suffix == PROGRAMS_SUFFIX and not path.name.startswith(TEMP_PREFIX)


def _is_values_entry(path: Path) -> bool:
    return path.suffix == VALUES_SUFFIX and not path.name.startswith(TEMP_PREFIX)


def _files(folder: Path) -> list[Path]:
    """The plain files directly in `folder` (none if it does not exist)."""
    try:
        return [p for p in folder.iterdir() if p.is_file()]
    except (FileNotFoundError, NotADirectoryError):
        return []


def _size(path: Path) -> int:
    """Bytes of a file, 0 if another process removed it meanwhile."""
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _summary(folder: Path, is_entry) -> dict[str, Any]:
    files = _files(folder)
    return {"path": str(folder), "entries": sum(1 for p in files if is_entry(p)),
            "bytes": sum(_size(p) for p in files)}


def info() -> dict[str, Any]:
    """Where the cache is, whether it is on, and how big it is.

    Returns a JSON-friendly dict: `path` (the cache folder), `enabled` (False under
    `QLEARN_NO_CACHE`), `bytes` and `entries` (every kind together), `compiled` (XLA's compiled
    programs), `programs` (serialised programs) and `values` (each `{"path", "entries", "bytes"}`),
    and `jax_cache_dir`: the folder of JAX's own
    `JAX_COMPILATION_CACHE_DIR` when the user set one (JAX then compiles into it, not into ours),
    else None.
    """
    kinds = {name: _summary(folder, is_entry) for name, (folder, is_entry) in _kinds().items()}
    return {
        "path": str(cache_dir()),
        "enabled": enabled(),
        "bytes": sum(kind["bytes"] for kind in kinds.values()),
        "entries": sum(kind["entries"] for kind in kinds.values()),
        **kinds,
        "jax_cache_dir": os.environ.get(JAX_DIR_VARIABLE) or None,
    }


def _kinds() -> dict[str, tuple[Path, Callable[[Path], bool]]]:
    """Each kind of entry: its subfolder and which of its files are entries."""
    return {"compiled": (compiled_dir(), _is_compiled_entry), "programs": (programs_dir(), _is_program_entry),
            "values": (values_dir(), _is_values_entry)}


def _removable(path: Path) -> bool:
    """Whether `clear` may delete `path`: only files that qlearn or JAX's cache write."""
    name = path.name
    return (name.startswith(TEMP_PREFIX) or name == JAX_LOCK_FILE or name.endswith(COMPILED_SUFFIXES)
            or path.suffix in (VALUES_SUFFIX, PROGRAMS_SUFFIX))


def clear() -> dict[str, Any]:
    """Delete every cached entry; returns `{"path", "removed_entries", "removed_bytes"}`.

    Only the cache's own files in `xla/`, `programs/` and `values/` are removed (anything else a user put in
    `$QLEARN_CACHE_DIR` stays), then those subfolders if they are empty. Safe while another
    process uses the cache: it finds the entry gone and compiles or computes it again.
    """
    removed_entries = removed_bytes = 0
    for folder, is_entry in _kinds().values():
        for path in _files(folder):
            if not _removable(path):
                continue
            size = _size(path)
            try:
                path.unlink()
            except FileNotFoundError:  # another process removed it first
                continue
            removed_bytes += size
            removed_entries += int(is_entry(path))
        try:
            folder.rmdir()
        except OSError:  # missing, or holds files that are not ours
            pass
    return {"path": str(cache_dir()), "removed_entries": removed_entries, "removed_bytes": removed_bytes}
