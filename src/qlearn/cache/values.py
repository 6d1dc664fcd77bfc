"""Values computed once per env and kept on disk: plain `.npz` files, never a pickle.

An entry is one `.npz` in `qlearn.cache.folder.values_dir()` holding named arrays, the scalars
as a JSON string and the full key as a JSON string. Its file name is a digest of the key, so a
different key (another env option, gamma, or a changed format) is another file; the stored key is
compared on reading as well, so a digest collision cannot return the wrong values.

Writes go to a temporary file renamed into place (`os.replace`), so a reader never sees half a
file. Reads are defensive: a missing, unreadable, truncated or mismatched file is a miss, and the
caller computes the values again and stores them over it. A cache that cannot be written (a
read-only home, a full disk) only costs the recomputation next time. `QLEARN_NO_CACHE=1` turns it
off. What the key must hold to be exact is the caller's business (see `qlearn.mdp.optimal`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import re
from pathlib import Path
from typing import Any

import numpy as np

from qlearn.cache.folder import VALUES_SUFFIX, enabled, values_dir, write_atomically

# Bump when the layout of an entry changes: every older entry then misses.
FORMAT_VERSION = 1
_KEY_FIELD = "__key__"
_SCALARS_FIELD = "__scalars__"

logger = logging.getLogger("qlearn")


def _key_text(kind: str, key: dict[str, Any]) -> str:
    """The canonical JSON of a key (sorted, with the kind and the format version)."""
    return json.dumps({"kind": kind, "format": FORMAT_VERSION, **key}, sort_keys=True, default=_plain)


def _plain(value):
    """JSON for what json cannot write: arrays in full (their repr elides), else the repr."""
    return value.tolist() if hasattr(value, "tolist") else repr(value)


def entry_path(kind: str, key: dict[str, Any]) -> Path:
    """The file an entry of `kind` under `key` lives in (readable prefix, then the key's digest)."""
    label = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{kind}-{key.get('env', '')}").strip("_")[:60]
    digest = hashlib.sha256(_key_text(kind, key).encode()).hexdigest()[:32]
    return values_dir() / f"{label}-{digest}{VALUES_SUFFIX}"


def load(kind: str, key: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """The `(arrays, scalars)` stored under `key`, or None (no entry, damaged, or cache off)."""
    if not enabled():
        return None
    path = entry_path(kind, key)
    try:
        with np.load(path, allow_pickle=False) as stored:
            contents = {name: stored[name] for name in stored.files}
        if str(contents.pop(_KEY_FIELD)) != _key_text(kind, key):
            return None
        scalars = json.loads(str(contents.pop(_SCALARS_FIELD)))
    except FileNotFoundError:
        return None
    except Exception as error:  # damaged or foreign file: a miss, recomputed and overwritten
        logger.debug("qlearn: ignoring the damaged value cache entry %s (%s)", path, error)
        return None
    if not isinstance(scalars, dict):
        return None
    return contents, scalars


def save(kind: str, key: dict[str, Any], arrays: dict[str, np.ndarray], scalars: dict[str, Any]) -> None:
    """Store `arrays` and JSON-able `scalars` under `key`, atomically; a failure is only logged."""
    if not enabled():
        return
    path = entry_path(kind, key)
    fields = {name: np.asarray(value) for name, value in arrays.items()}
    fields[_KEY_FIELD] = np.asarray(_key_text(kind, key))
    fields[_SCALARS_FIELD] = np.asarray(json.dumps(scalars))
    try:
        write_atomically(path, lambda out: np.savez(out, **fields))
    except OSError as error:
        logger.debug("qlearn: could not write the value cache entry %s (%s)", path, error)


def load_record(kind: str, key: dict[str, Any], record_type, shapes: dict[str, tuple] | None = None):
    """A dataclass of type `record_type` stored by `save_record`, or None.

    None also when the entry's fields are not exactly the dataclass's, or an array's shape is not
    the one in `shapes` (name -> shape), so an entry from another layout is never half-read.
    """
    stored = load(kind, key)
    if stored is None:
        return None
    arrays, scalars = stored
    names = {field.name for field in dataclasses.fields(record_type)}
    if set(arrays) & set(scalars) or set(arrays) | set(scalars) != names:
        return None
    if any(name not in arrays or arrays[name].shape != shape for name, shape in (shapes or {}).items()):
        return None
    return record_type(**arrays, **scalars)


def save_record(kind: str, key: dict[str, Any], record) -> None:
    """Store a dataclass whose fields are numpy arrays or JSON-able scalars (see `load_record`)."""
    fields = {field.name: getattr(record, field.name) for field in dataclasses.fields(record)}
    arrays = {name: value for name, value in fields.items() if isinstance(value, np.ndarray)}
    save(kind, key, arrays, {name: value for name, value in fields.items() if name not in arrays})


def digest_files(paths) -> str:
    """sha256 over the names and bytes of `paths`, in the order given."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(Path(path).name.encode() + b"\0" + Path(path).read_bytes())
    return digest.hexdigest()


def digest_arrays(record) -> str:
    """sha256 over a dataclass of arrays (each field's name, dtype, shape and bytes)."""
    digest = hashlib.sha256()
    for field in dataclasses.fields(record):
        array = np.ascontiguousarray(np.asarray(getattr(record, field.name)))
        digest.update(f"{field.name}:{array.dtype.str}{array.shape}".encode() + array.tobytes())
    return digest.hexdigest()
