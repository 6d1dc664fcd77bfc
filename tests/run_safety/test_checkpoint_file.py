"""checkpoint.npz holds named trees and metadata in one atomic file and reads back checked
(prepares issue 14, item 1; damaged files are one sentence, item 5)."""

from __future__ import annotations

import io
import json
import time
import zipfile

import jax.numpy as jnp
import numpy as np
import pytest

from qlearn.runs.checkpoint_file import read_checkpoint, write_checkpoint
from qlearn.errors import QlearnError


def lanes_template():
    return {"q": jnp.zeros((4, 6, 2)), "step": jnp.zeros(4, jnp.int32), "key": jnp.zeros((4, 2), jnp.uint32),
            "buffer": (jnp.zeros((4, 8, 3)), jnp.zeros((4, 8), bool))}


def filled(template, seed=0):
    rng = np.random.default_rng(seed)
    return {"q": rng.normal(size=(4, 6, 2)).astype(np.float32), "step": np.arange(4, dtype=np.int32),
            "key": rng.integers(0, 2**32, size=(4, 2), dtype=np.uint32),
            "buffer": (rng.normal(size=(4, 8, 3)).astype(np.float32), rng.random((4, 8)) < 0.5)}


def assert_trees_equal(a, b):
    import jax

    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        assert x.dtype == y.dtype and np.array_equal(x, y)


def test_trees_none_and_metadata_come_back_exactly(tmp_path):
    lanes = filled(lanes_template())
    best = {"w": np.full((4, 3), 2.5, np.float32)}
    meta = {"chunks": [{"episodes_done_min": 10, "seconds": 0.25}], "eval_log": [], "tracker_step": 7}
    write_checkpoint(tmp_path / "checkpoint.npz", {"lanes": lanes, "best_params": best, "best_return": None}, meta)
    trees, back = read_checkpoint(tmp_path / "checkpoint.npz", {"lanes": lanes_template(), "best_params": best,
                                                                "best_return": np.zeros(4)})
    assert_trees_equal(trees["lanes"], lanes)
    assert_trees_equal(trees["best_params"], best)
    assert trees["best_return"] is None and back == meta


def test_todays_checkpoints_read_as_the_lanes(tmp_path):
    """runs.save_checkpoint writes leaf_000, leaf_001, ... of the lanes and nothing else."""
    import jax

    lanes = filled(lanes_template())
    np.savez(tmp_path / "checkpoint.npz", **{f"leaf_{i:03d}": leaf for i, leaf in enumerate(jax.tree.leaves(lanes))})
    trees, meta = read_checkpoint(tmp_path / "checkpoint.npz", {"lanes": lanes_template()})
    assert_trees_equal(trees["lanes"], lanes) and meta == {}


def huge_header_file() -> bytes:
    """A valid zip whose q leaf's .npy header claims 10^12 float32 (4 TB) and holds 16 bytes."""
    good = io.BytesIO()
    write_checkpoint_to(good)
    source = zipfile.ZipFile(io.BytesIO(good.getvalue()))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as target:
        for name in source.namelist():
            data = source.read(name)
            if name == "lanes.000.npy":
                header = io.BytesIO()
                np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False,
                                                              "shape": (10**12,)})
                data = header.getvalue() + b"\0" * 16
            target.writestr(name, data)
    return out.getvalue()


def write_checkpoint_to(buffer):
    lanes = filled(lanes_template())
    arrays = __import__("qlearn.runs.checkpoint_file", fromlist=["x"]).checkpoint_arrays(
        {"lanes": lanes}, {"chunks": [{"seconds": 1.0}] * 5})
    np.savez(buffer, **arrays)


def damaged_files() -> dict[str, bytes]:
    good = io.BytesIO()
    write_checkpoint_to(good)
    data = good.getvalue()
    files = {"empty": b"", "text": b"not a zip at all", "huge header": huge_header_file()}
    files.update({f"truncated to {n}": data[:n] for n in (10, 100, len(data) // 2, len(data) - 30)})
    rng = np.random.default_rng(1)
    for i in range(6):  # garble a few bytes anywhere
        garbled = bytearray(data)
        for where in rng.integers(0, len(data), size=8):
            garbled[where] ^= 0xFF
        files[f"garbled {i}"] = bytes(garbled)
    return files


@pytest.mark.parametrize("name", list(damaged_files()))
def test_a_damaged_checkpoint_is_one_sentence_within_a_second(tmp_path, name):
    path = tmp_path / "checkpoint.npz"
    path.write_bytes(damaged_files()[name])
    started = time.perf_counter()
    try:
        trees, _ = read_checkpoint(path, {"lanes": lanes_template()})
    except QlearnError as error:
        assert str(path) in str(error) and "\n" not in str(error)
    else:  # a garbled byte can land where it changes nothing that is read (zip padding, a comment)
        assert name.startswith("garbled") and trees["lanes"]["q"].shape == (4, 6, 2)
    assert time.perf_counter() - started < 1.0


def test_a_checkpoint_of_another_config_is_refused_naming_what_differs(tmp_path):
    path = tmp_path / "checkpoint.npz"
    write_checkpoint(path, {"lanes": filled(lanes_template())}, {})
    other = {**lanes_template(), "q": jnp.zeros((4, 7, 2))}
    with pytest.raises(QlearnError, match=r"lanes\['q'\] \(lanes\.003\) is float32\[4, 6, 2\], the run needs float32\[4, 7, 2\]"):
        read_checkpoint(path, {"lanes": other})
    with pytest.raises(QlearnError, match="holds 5 arrays for 'lanes', the run's config needs 4"):
        read_checkpoint(path, {"lanes": {k: v for k, v in lanes_template().items() if k != "key"}})
    with pytest.raises(QlearnError, match="holds no 'best_params'"):
        read_checkpoint(path, {"lanes": lanes_template(), "best_params": {"w": jnp.zeros(4)}})
    meta = json.dumps({"format": 2, "trees": "many"}).encode()
    np.savez(path, **{"meta.json": np.frombuffer(meta, np.uint8)})
    with pytest.raises(QlearnError, match="without its list of trees"):
        read_checkpoint(path, {"lanes": lanes_template()})
