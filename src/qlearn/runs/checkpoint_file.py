"""checkpoint.npz as one self-contained file: named pytrees and their metadata, read back checked.

Resuming exactly (issue 14, item 1) needs more than the lanes: each lane's best parameters and
their evaluation, the evaluation log and keys, the trackers' step, the chunk log. Kept in
run.json, they could disagree with the checkpoint after a crash between the two writes; kept
here, one atomic write holds them all. The file stays a plain .npz (no pickles):

    <name>.<i:03d>   leaf i of the pytree <name> (jax.tree.leaves order), any dtype and shape
    meta.json        uint8 bytes of a JSON object: {"format": 2, "trees": {name: leaf count, or
                     -1 for None}, **the caller's metadata}

Reading takes a template per tree (a fresh run's, of the same config) and checks every leaf's
dtype and shape in the .npy header before reading its data, so a damaged or foreign file is one
sentence and a header claiming a huge shape allocates nothing. A checkpoint of format 1 (leaves
`leaf_000`, ... of the lanes, no metadata) reads as the tree "lanes".
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any, Mapping

import jax
import numpy as np

from qlearn.errors import QlearnError
from qlearn.runs.storage import atomic_write

FORMAT = 2
META = "meta.json"
MAX_META_BYTES = 64 << 20


def checkpoint_arrays(trees: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The arrays of the .npz for `trees` (name -> pytree or None) and JSON-able `meta`."""
    arrays, counts = {}, {}
    for name, tree in trees.items():
        if "." in name:
            raise ValueError(f"tree names may not hold a dot, got {name!r}")
        leaves = [] if tree is None else jax.tree.leaves(tree)
        counts[name] = -1 if tree is None else len(leaves)
        arrays.update({f"{name}.{i:03d}": np.asarray(leaf) for i, leaf in enumerate(leaves)})
    text = json.dumps({**meta, "format": FORMAT, "trees": counts})
    arrays[META] = np.frombuffer(text.encode(), np.uint8)
    return arrays


def write_checkpoint(path: Path, trees: Mapping[str, Any], meta: Mapping[str, Any]) -> None:
    """Write `trees` and `meta` to `path` atomically (the previous checkpoint stays whole on failure)."""
    arrays = checkpoint_arrays(trees, meta)
    atomic_write(Path(path), lambda f: np.savez(f, **arrays), mode="wb")


def read_checkpoint(path: Path, templates: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The trees (in the structure of `templates`, as numpy leaves) and the metadata in `path`.

    A tree saved as None comes back as None; a tree the file lacks is an error. Raises
    QlearnError, naming the file, for anything unreadable, truncated, foreign or mismatched.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            members = {name[:-4]: name for name in archive.namelist() if name.endswith(".npy")}
            meta = _read_meta(archive, members, path)
            trees = {name: _read_tree(archive, members, name, template, meta["trees"], path)
                     for name, template in templates.items()}
    except (OSError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, KeyError) as error:
        if isinstance(error, QlearnError):
            raise
        raise QlearnError(f"{path} is unreadable ({type(error).__name__}: {error}); the run cannot be resumed "
                          "from it.") from None
    return trees, {k: v for k, v in meta.items() if k not in ("format", "trees")}


def _read_meta(archive: zipfile.ZipFile, members: dict[str, str], path: Path) -> dict[str, Any]:
    if META not in members:
        count = sum(1 for name in members if name.startswith("leaf_"))
        if count == len(members) and count:  # format 1: the lanes alone
            return {"format": 1, "trees": {"lanes": count}}
        raise QlearnError(f"{path} is not a qlearn checkpoint (it has no {META}).")
    text = _read_array(archive, members[META], np.dtype(np.uint8), None, path, limit=MAX_META_BYTES).tobytes()
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError):
        raise QlearnError(f"{path} has a damaged {META}; the run cannot be resumed from it.") from None
    counts = meta.get("trees") if isinstance(meta, dict) else None
    if not isinstance(counts, dict) or not all(isinstance(n, int) for n in counts.values()):
        raise QlearnError(f"{path} has a {META} without its list of trees; the run cannot be resumed from it.")
    return meta


def _read_tree(archive, members, name: str, template: Any, counts: dict[str, int], path: Path):
    if name not in counts:
        raise QlearnError(f"{path} holds no {name!r} (it was written by an older or other qlearn); "
                          "the run cannot be resumed from it.")
    if counts[name] == -1:
        return None
    with_paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    expected = [leaf for _, leaf in with_paths]
    if counts[name] != len(expected):
        raise QlearnError(f"{path} holds {counts[name]} arrays for {name!r}, the run's config needs "
                          f"{len(expected)}; was it written by another config?")
    key = (lambda i: f"leaf_{i:03d}") if "leaf_000" in members else (lambda i: f"{name}.{i:03d}")
    leaves = []
    for i, want in enumerate(expected):
        want = np.asarray(want)
        if key(i) not in members:
            raise QlearnError(f"{path} is missing {key(i)}; the run cannot be resumed from it.")
        label = f"{name}{jax.tree_util.keystr(with_paths[i][0])}"
        leaves.append(_read_array(archive, members[key(i)], want.dtype, want.shape, path, label=label))
    return jax.tree.unflatten(treedef, leaves)


def _read_array(archive: zipfile.ZipFile, member: str, dtype: np.dtype, shape, path: Path,
                limit: int | None = None, label: str = META) -> np.ndarray:
    """One member, its header checked against `dtype` and `shape` (or 1-D of at most `limit`
    items) before any data is read."""
    with archive.open(member) as file:
        version = np.lib.format.read_magic(file)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        found_shape, fortran, found_dtype = read_header(file)
    fits = found_shape == tuple(shape) if shape is not None else (len(found_shape) == 1 and found_shape[0] <= limit)
    if found_dtype != dtype or not fits or fortran:
        raise QlearnError(f"{path}: {label} ({member[:-4]}) is {found_dtype}{list(found_shape)}, the run needs "
                          f"{dtype}{list(shape) if shape is not None else ' bytes'}; was it written by another config?")
    with archive.open(member) as file:
        return np.lib.format.read_array(file, allow_pickle=False)
