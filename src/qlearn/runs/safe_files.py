"""Readers of files from disk, which are untrusted input: each checks before it allocates.

A run folder may be truncated by a crash, garbled by a bad copy or written by someone else: an
empty or cut-off JSON, a .npy header that claims a shape of 10^12 elements, JSON nested 10^5
deep, a Q-table of NaN or of strings, an .npz that is not a zip. Every reader here validates
what it can before reading the data (the file's size and kind, an .npy header's dtype and shape,
an .npz's member list and their headers) and turns every failure into one `QlearnError` sentence
naming the file and what is wrong with it. None of them unpickles, follows a FIFO or device
(they would block), or reads more than `max_bytes`.

    record = read_json(path / "run.json", max_bytes=MB, what="run record", expect=dict)
    q = read_npy(path / "qtable.npy", dtype_kinds="f", ndim=3, finite=True, what="Q-table")
    leaves = read_npz(path / "checkpoint.npz", what="checkpoint")
    blob = read_msgpack(path / "params_best.msgpack", template=params, what="network parameters")
    frame = read_csv(path / "metrics.csv", columns=["seed", "episode"], what="metrics")

The writers (atomic: a temporary file, then a rename) are `qlearn.runs.write_json` and friends.
"""

from __future__ import annotations

import json
import math
import stat
import zipfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from qlearn.errors import QlearnError
from qlearn.limits import format_bytes

MB = 1024**2
JSON_MAX_BYTES = 64 * MB
JSON_MAX_DEPTH = 64  # run.json is 4 deep; nothing qlearn writes comes near
ARRAY_MAX_BYTES = 4 * 1024 * MB
CSV_MAX_BYTES = 1024 * MB
NPZ_MAX_MEMBERS = 10_000
CUT_HINT = "it was probably being written when its process stopped"
NUMBER_KINDS = "biuf"  # bool, signed and unsigned integers, floats


def _fail(path, what: str, problem: str, hint: str = "") -> QlearnError:
    return QlearnError(f"The {what} {path} {problem}{'; ' + hint if hint else ''}.")


def _open_checked(path, what: str, max_bytes: int):
    """The file opened for binary reading, after checking it is a regular, non-empty file within
    `max_bytes` (a FIFO or a device would block or never end)."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise _fail(path, what, "does not exist") from None
    except OSError as error:
        raise _fail(path, what, f"cannot be read ({error.strerror or type(error).__name__})") from None
    if not stat.S_ISREG(info.st_mode):
        raise _fail(path, what, "is not a regular file")
    if info.st_size == 0:
        raise _fail(path, what, "is empty", CUT_HINT)
    if info.st_size > max_bytes:
        raise _fail(path, what, f"is {format_bytes(info.st_size)}, more than the {format_bytes(max_bytes)} "
                                f"such a file may have")
    try:
        return open(path, "rb"), info.st_size
    except OSError as error:
        raise _fail(path, what, f"cannot be read ({error.strerror or type(error).__name__})") from None


def read_bytes(path, *, max_bytes: int, what: str = "file") -> bytes:
    """The whole file, checked to be a regular, non-empty file of at most `max_bytes`."""
    handle, _ = _open_checked(path, what, max_bytes)
    with handle:
        try:
            return handle.read()
        except OSError as error:
            raise _fail(path, what, f"cannot be read ({error.strerror or type(error).__name__})") from None


# -- JSON -----------------------------------------------------------------------------------------
def json_depth(value: Any) -> int:
    """Nesting depth of parsed JSON (a scalar is 0, [1] is 1), walked without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict):
            stack.extend((child, depth + 1) for child in node.values())
        elif isinstance(node, list):
            stack.extend((child, depth + 1) for child in node)
        else:
            continue
        deepest = max(deepest, depth + 1)
    return deepest


def read_json(path, *, max_bytes: int = JSON_MAX_BYTES, max_depth: int = JSON_MAX_DEPTH, what: str = "JSON file",
              expect: type | None = None, hint: str = "") -> Any:
    """Parsed JSON from `path`, or one sentence: missing, empty, too large, not UTF-8, not JSON
    (with the line and column), nested deeper than `max_depth`, or not of type `expect`."""
    data = read_bytes(path, max_bytes=max_bytes, what=what)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise _fail(path, what, f"is not UTF-8 text (byte {error.start})", hint) from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        cut = error.pos >= len(text.rstrip())
        where = f"{error.msg} at line {error.lineno}, column {error.colno}"
        problem = "ends before its JSON does" if cut else f"is not valid JSON ({where})"
        raise _fail(path, what, problem, hint or (CUT_HINT if cut else "")) from None
    except RecursionError:  # the C parser's own limit, far deeper than max_depth
        raise _fail(path, what, f"is nested deeper than {max_depth} levels", hint) from None
    if json_depth(value) > max_depth:
        raise _fail(path, what, f"is nested deeper than {max_depth} levels", hint)
    if expect is not None and not isinstance(value, expect):
        raise _fail(path, what, f"holds a JSON {type(value).__name__}, not a JSON {_json_name(expect)}", hint)
    return value


def _json_name(kind: type) -> str:
    return {dict: "object", list: "array", str: "string"}.get(kind, kind.__name__)


# -- .npy -----------------------------------------------------------------------------------------
def _check_header(path, what, shape, fortran_order, dtype, *, available: int, max_bytes: int, dtype_kinds: str,
                  ndim: int | None, expect_shape) -> int:
    """Bytes of the array data the header describes, after checking them; one sentence if wrong."""
    if not isinstance(fortran_order, bool):
        raise _fail(path, what, "has a malformed .npy header (fortran_order is not true or false)")
    if dtype.hasobject:
        raise _fail(path, what, "holds Python objects (a pickle), which qlearn never loads")
    if dtype.kind not in dtype_kinds:
        kind = "strings" if dtype.kind in "US" else f"values of type {dtype}"
        raise _fail(path, what, f"holds {kind} where numbers are required" if set(dtype_kinds) <= set(NUMBER_KINDS)
                    else f"holds {kind}, not one of the kinds {dtype_kinds!r}")
    if not isinstance(shape, tuple) or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise _fail(path, what, f"has a malformed .npy header (shape {shape!r})")
    if ndim is not None and len(shape) != ndim:
        raise _fail(path, what, f"has shape {shape}, not the {ndim} dimensions expected")
    if expect_shape is not None and tuple(shape) != tuple(expect_shape):
        raise _fail(path, what, f"has shape {shape}, not the expected {tuple(expect_shape)}")
    nbytes = math.prod(shape) * dtype.itemsize  # Python ints: no overflow
    if nbytes > max_bytes:
        raise _fail(path, what, f"has a header claiming shape {shape} ({format_bytes(nbytes)}), more than the "
                                f"{format_bytes(max_bytes)} allowed")
    if nbytes > available:
        raise _fail(path, what, f"is truncated: its header claims {nbytes:,} bytes of data but only {available:,} "
                                f"follow", CUT_HINT)
    return nbytes


def _read_npy_stream(handle, path, what, size: int, *, max_bytes, dtype_kinds, ndim, shape, finite) -> np.ndarray:
    """An array from an open .npy stream of `size` bytes, header checked before the data is read."""
    try:
        major, _ = np.lib.format.read_magic(handle)
        if major not in (1, 2):  # version 3 (UTF-8 field names) is never written for numeric arrays
            raise ValueError(f"unsupported .npy version {major}")
        read_header = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
        header = read_header(handle)
    except Exception as error:  # noqa: BLE001  (numpy's header parser raises tokenize and syntax errors too)
        detail = str(error).splitlines()[0][:120] if str(error) else type(error).__name__
        raise _fail(path, what, f"is not a .npy array ({detail})") from None
    claimed_shape, fortran_order, dtype = header
    available = size - handle.tell()
    nbytes = _check_header(path, what, claimed_shape, fortran_order, dtype, available=available, max_bytes=max_bytes,
                           dtype_kinds=dtype_kinds, ndim=ndim, expect_shape=shape)
    data = handle.read(nbytes)
    if len(data) < nbytes:
        raise _fail(path, what, f"is truncated: its header claims {nbytes:,} bytes of data but only {len(data):,} "
                                f"follow")
    order = "F" if fortran_order else "C"
    array = np.frombuffer(data, dtype=dtype).reshape(claimed_shape, order=order).copy()
    if finite and array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        bad = int(np.size(array) - np.count_nonzero(np.isfinite(array)))
        raise _fail(path, what, f"holds {bad:,} NaN or infinite values where finite numbers are required")
    return array


def read_npy(path, *, max_bytes: int = ARRAY_MAX_BYTES, dtype_kinds: str = NUMBER_KINDS, ndim: int | None = None,
             shape: Sequence[int] | None = None, finite: bool = False, what: str = "array") -> np.ndarray:
    """A .npy array, its header (dtype kind, number of dimensions, shape, size) validated before
    anything is allocated; `finite` also refuses NaN and infinities. Never unpickles."""
    handle, size = _open_checked(path, what, max_bytes + 65536)
    with handle:
        return _read_npy_stream(handle, path, what, size, max_bytes=max_bytes, dtype_kinds=dtype_kinds, ndim=ndim,
                                shape=shape, finite=finite)


# -- .npz -----------------------------------------------------------------------------------------
def read_npz(path, *, max_bytes: int = ARRAY_MAX_BYTES, max_members: int = NPZ_MAX_MEMBERS,
             members: Sequence[str] | None = None, dtype_kinds: str = NUMBER_KINDS, finite: bool = False,
             what: str = "archive") -> dict[str, np.ndarray]:
    """{name: array} of an .npz (names without ".npy"); the member list is checked first (count,
    names, uncompressed sizes), then each member's header, before any array is read.

    `members`, when given, are the names that must be there (others are refused too).
    """
    handle, _ = _open_checked(path, what, max_bytes + 65536 * 16)
    with handle:
        try:
            archive = zipfile.ZipFile(handle)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError):
            raise _fail(path, what, "is not an .npz archive (not a readable zip file)",
                        CUT_HINT) from None
        with archive:
            return _read_members(archive, path, what, max_bytes=max_bytes, max_members=max_members, members=members,
                                 dtype_kinds=dtype_kinds, finite=finite)


def _read_members(archive, path, what, *, max_bytes, max_members, members, dtype_kinds, finite):
    infos = archive.infolist()
    if not infos:
        raise _fail(path, what, "holds no arrays")
    if len(infos) > max_members:
        raise _fail(path, what, f"lists {len(infos):,} members, more than the {max_members:,} allowed")
    names = [info.filename[:-4] if info.filename.endswith(".npy") else info.filename for info in infos]
    odd = [info.filename for info in infos if not info.filename.endswith(".npy") or info.is_dir()]
    if odd:
        raise _fail(path, what, f"holds {odd[0]!r}, which is not a .npy array")
    if members is not None and sorted(names) != sorted(members):
        missing = sorted(set(members) - set(names))
        raise _fail(path, what, f"lacks the array {missing[0]!r}" if missing
                    else f"holds the unexpected array {sorted(set(names) - set(members))[0]!r}")
    total = sum(info.file_size for info in infos)
    if total > max_bytes:
        raise _fail(path, what, f"claims {format_bytes(total)} of arrays, more than the {format_bytes(max_bytes)} "
                                f"allowed")
    arrays = {}
    for name, info in zip(names, infos):
        try:
            with archive.open(info) as member:
                arrays[name] = _read_npy_stream(member, path, f"{what} member {name!r} of", info.file_size,
                                                max_bytes=max_bytes, dtype_kinds=dtype_kinds, ndim=None, shape=None,
                                                finite=finite)
        except QlearnError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError) as error:
            raise _fail(path, what, f"has a damaged member {name!r} ({str(error).splitlines()[0][:120]})") from None
    return arrays


# -- .msgpack (flax.serialization) ----------------------------------------------------------------
def read_msgpack(path, *, max_bytes: int = ARRAY_MAX_BYTES, template: Any = None, what: str = "parameter file"):
    """Flax-serialized bytes of at most `max_bytes`; with a `template` pytree, restored into its
    structure and checked leaf by leaf to have the template's shapes (and be finite floats)."""
    data = read_bytes(path, max_bytes=max_bytes, what=what)
    if template is None:
        return data
    import jax
    from flax import serialization

    try:
        restored = serialization.from_bytes(jax.tree.map(np.asarray, template), data)
    except Exception as error:  # noqa: BLE001  (a garbled stream can raise almost anything in msgpack)
        if isinstance(error, MemoryError):
            raise
        detail = str(error).splitlines()[0][:120] if str(error) else type(error).__name__
        raise _fail(path, what, f"is unreadable or does not match the expected structure ({detail})") from None
    restored_leaves, expected = jax.tree.leaves(restored), jax.tree.leaves(template)
    if len(restored_leaves) != len(expected):
        raise _fail(path, what, f"holds {len(restored_leaves)} arrays, not the {len(expected)} expected")
    for got, want in zip(restored_leaves, expected):
        got = np.asarray(got)
        if got.shape != np.shape(want) or got.dtype.kind not in NUMBER_KINDS:
            raise _fail(path, what, f"holds an array of shape {got.shape} and type {got.dtype} where "
                                    f"{np.shape(want)} numbers are expected", "it may come from a run of another network")
        if got.dtype.kind == "f" and not np.all(np.isfinite(got)):
            raise _fail(path, what, "holds NaN or infinite parameters", "the training diverged")
    return restored


# -- CSV ------------------------------------------------------------------------------------------
def read_csv(path, *, max_bytes: int = CSV_MAX_BYTES, columns: Sequence[str] = (), numeric: Sequence[str] = (),
             what: str = "CSV file", **read_options):
    """A pandas DataFrame of a CSV of at most `max_bytes`; `columns` must be present and those in
    `numeric` must hold numbers only (no text, no blanks). Other checks are the caller's."""
    import pandas as pd

    handle, _ = _open_checked(path, what, max_bytes)
    with handle:
        try:
            frame = pd.read_csv(handle, **read_options)
        except pd.errors.EmptyDataError:
            raise _fail(path, what, "has no columns") from None
        except (pd.errors.ParserError, UnicodeDecodeError, ValueError, OSError) as error:
            detail = str(error).strip().splitlines()[0][:120] if str(error).strip() else type(error).__name__
            raise _fail(path, what, f"is not a readable CSV ({detail})") from None
    missing = [column for column in columns if column not in frame.columns]
    if missing:
        shown = ", ".join(map(str, frame.columns[:8])) + (", ..." if len(frame.columns) > 8 else "")
        raise _fail(path, what, f"has no {missing[0]!r} column (it has {shown or 'none'})")
    for column in numeric:
        values = pd.to_numeric(frame[column], errors="coerce")
        if values.isna().any():
            row = int(np.flatnonzero(values.isna().to_numpy())[0])
            raise _fail(path, what, f"has {frame[column].iloc[row]!r} in row {row} of {column!r}, where a number is "
                                    f"required")
    return frame

