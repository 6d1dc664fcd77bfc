"""Fuzz the readers of untrusted files: truncated, garbled, empty, oversized and deeply nested
files give one QlearnError sentence naming the file, never another exception, never a hang."""

from __future__ import annotations

import io
import json
import os
import zipfile

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qlearn.runs import safe_files
from qlearn.errors import QlearnError
from qlearn.runs import write_json, write_npy, write_npz

from hang_guard import call_within

SECONDS = 5.0


def assert_sentence_or_value(outcome, path):
    """A value, or one QlearnError sentence that names the file; nothing else."""
    error = outcome.get("error")
    if error is None:
        return outcome["value"]
    assert isinstance(error, QlearnError), f"{type(error).__name__}: {error}"
    message = str(error)
    assert "\n" not in message and message.endswith("."), message
    assert str(path) in message, message
    return None


# -- valid files, written by qlearn's own writers -----------------------------------------------
def valid_files(folder):
    """{reader name: (path, reader call)} for one valid file of each kind."""
    from flax import serialization

    params = {"dense": {"kernel": np.ones((3, 2), np.float32), "bias": np.zeros(2, np.float32)}}
    write_json(folder / "run.json", {"kind": "qlearn-run", "config": {"env": "Taxi-v3", "hidden": [64, 64]}})
    write_npy(folder / "qtable.npy", np.arange(24, dtype=np.float32).reshape(2, 3, 4))
    write_npz(folder / "checkpoint.npz", {"leaf_000": np.ones(5, np.float32), "leaf_001": np.arange(3)})
    (folder / "params.msgpack").write_bytes(serialization.to_bytes(params))
    pd.DataFrame({"seed": [0, 0, 1], "episode": [0, 1, 0], "return": [1.0, 2.0, -1.0]}).to_csv(
        folder / "metrics.csv", index=False)
    return {
        "json": (folder / "run.json", lambda p: safe_files.read_json(p, what="run record", expect=dict)),
        "npy": (folder / "qtable.npy", lambda p: safe_files.read_npy(p, dtype_kinds="f", ndim=3, finite=True,
                                                                      what="Q-table")),
        "npz": (folder / "checkpoint.npz", lambda p: safe_files.read_npz(p, members=["leaf_000", "leaf_001"],
                                                                          what="checkpoint")),
        "msgpack": (folder / "params.msgpack", lambda p: safe_files.read_msgpack(p, template=params,
                                                                                  what="network parameters")),
        "csv": (folder / "metrics.csv", lambda p: safe_files.read_csv(p, columns=["seed", "return"],
                                                                       numeric=["return"], what="metrics")),
    }


KINDS = ("json", "npy", "npz", "msgpack", "csv")


@pytest.mark.parametrize("kind", KINDS)
def test_a_valid_file_reads_back(tmp_path, kind):
    path, read = valid_files(tmp_path)[kind]
    value = assert_sentence_or_value(call_within(SECONDS, read, path), path)
    assert value is not None
    if kind == "npy":
        np.testing.assert_array_equal(value, np.arange(24, dtype=np.float32).reshape(2, 3, 4))
    if kind == "npz":
        np.testing.assert_array_equal(value["leaf_001"], np.arange(3))
    if kind == "msgpack":
        np.testing.assert_array_equal(value["dense"]["kernel"], np.ones((3, 2)))


@pytest.mark.parametrize("kind", KINDS)
def test_every_truncation_is_a_sentence(tmp_path, kind):
    path, read = valid_files(tmp_path)[kind]
    original = path.read_bytes()
    cuts = sorted({0, 1, 2, 5, 8, 10, len(original) // 3, len(original) // 2, len(original) - 1})
    for cut in cuts:
        path.write_bytes(original[:cut])
        outcome = call_within(SECONDS, read, path)
        value = assert_sentence_or_value(outcome, path)
        if kind in ("json", "npy", "npz", "msgpack"):  # a cut-off binary or JSON file never passes as whole
            assert value is None, f"{kind} cut at {cut} of {len(original)} bytes was accepted"


@pytest.mark.parametrize("kind", KINDS)
def test_an_empty_file_says_empty(tmp_path, kind):
    path, read = valid_files(tmp_path)[kind]
    path.write_bytes(b"")
    error = call_within(SECONDS, read, path)["error"]
    assert isinstance(error, QlearnError) and "is empty" in str(error)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(KINDS), data=st.data())
def test_garbled_bytes_are_a_sentence_or_a_value(tmp_path, kind, data):
    path, read = valid_files(tmp_path)[kind]
    original = bytearray(path.read_bytes())
    positions = data.draw(st.lists(st.integers(0, len(original) - 1), min_size=1, max_size=8))
    for position in positions:
        original[position] = data.draw(st.integers(0, 255))
    path.write_bytes(bytes(original))
    assert_sentence_or_value(call_within(SECONDS, read, path), path)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(KINDS), junk=st.binary(min_size=1, max_size=300))
def test_random_bytes_are_a_sentence_or_a_value(tmp_path, kind, junk):
    path, read = valid_files(tmp_path)[kind]
    path.write_bytes(junk)
    assert_sentence_or_value(call_within(SECONDS, read, path), path)


def test_an_oversized_file_is_refused_before_reading(tmp_path):
    path = tmp_path / "big.json"
    path.write_text(json.dumps({"x": "y" * 5000}))
    error = call_within(SECONDS, safe_files.read_json, path, max_bytes=1000, what="summary")["error"]
    assert isinstance(error, QlearnError) and "more than" in str(error) and "summary" in str(error)


@pytest.mark.parametrize("depth", [65, 1000, 200_000])
def test_deeply_nested_json_is_refused(tmp_path, depth):
    path = tmp_path / "network.json"
    path.write_text("[" * depth + "]" * depth)
    error = call_within(SECONDS, safe_files.read_json, path, what="network description")["error"]
    assert isinstance(error, QlearnError) and "nested deeper than 64" in str(error)


def test_json_at_the_depth_limit_reads(tmp_path):
    path = tmp_path / "ok.json"
    path.write_text("[" * 64 + "]" * 64)
    assert safe_files.json_depth(safe_files.read_json(path)) == 64


def test_json_of_the_wrong_type_and_not_utf8(tmp_path):
    path = tmp_path / "run.json"
    path.write_text("[1, 2]")
    with pytest.raises(QlearnError, match="holds a JSON list, not a JSON object"):
        safe_files.read_json(path, expect=dict)
    path.write_bytes(b'{"a": "\xff"}')
    with pytest.raises(QlearnError, match="not UTF-8"):
        safe_files.read_json(path)


def npy_with_header(path, header: dict, data: bytes = b""):
    """A .npy file with a hand-written header (numpy's writer refuses lies)."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, header)
    path.write_bytes(buffer.getvalue() + data)


def test_a_header_claiming_a_huge_shape_is_refused_without_allocating(tmp_path):
    path = tmp_path / "qtable.npy"
    npy_with_header(path, {"descr": "<f4", "fortran_order": False, "shape": (10**6, 10**6)}, b"\0" * 64)
    error = call_within(SECONDS, safe_files.read_npy, path, what="Q-table")["error"]
    assert isinstance(error, QlearnError) and "header claiming shape (1000000, 1000000)" in str(error)


def test_a_header_claiming_more_than_follows_is_truncated(tmp_path):
    path = tmp_path / "qtable.npy"
    npy_with_header(path, {"descr": "<f4", "fortran_order": False, "shape": (100, 6)}, b"\0" * 64)
    with pytest.raises(QlearnError, match="is truncated: its header claims 2,400 bytes of data but only 64 follow"):
        safe_files.read_npy(path)


def test_nan_strings_objects_and_wrong_shapes_in_a_q_table(tmp_path):
    path = tmp_path / "qtable.npy"
    np.save(path, np.array([[1.0, np.nan], [0.0, np.inf]]))
    with pytest.raises(QlearnError, match="holds 2 NaN or infinite values where finite numbers are required"):
        safe_files.read_npy(path, finite=True, what="Q-table")
    np.save(path, np.array([["a", "b"]]))
    with pytest.raises(QlearnError, match="holds strings where numbers are required"):
        safe_files.read_npy(path, what="Q-table")
    np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(QlearnError, match="pickle"):
        safe_files.read_npy(path, what="Q-table")
    np.save(path, np.zeros((2, 3)))
    with pytest.raises(QlearnError, match=r"has shape \(2, 3\), not the expected \(3, 2\)"):
        safe_files.read_npy(path, shape=(3, 2))
    with pytest.raises(QlearnError, match="not the 3 dimensions expected"):
        safe_files.read_npy(path, ndim=3)


def test_a_fortran_ordered_array_reads_in_its_order(tmp_path):
    path = tmp_path / "a.npy"
    array = np.asfortranarray(np.arange(6.0).reshape(2, 3))
    np.save(path, array)
    np.testing.assert_array_equal(safe_files.read_npy(path), array)


def test_npz_members_are_listed_and_checked_first(tmp_path):
    path = tmp_path / "checkpoint.npz"
    with zipfile.ZipFile(path, "w") as archive:  # a zip whose member claims a huge array
        buffer = io.BytesIO()
        np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
        archive.writestr("leaf_000.npy", buffer.getvalue())
    error = call_within(SECONDS, safe_files.read_npz, path, what="checkpoint")["error"]
    assert isinstance(error, QlearnError) and "member 'leaf_000'" in str(error) and "header claiming" in str(error)
    np.savez(path, leaf_000=np.ones(2))
    with pytest.raises(QlearnError, match="lacks the array 'leaf_001'"):
        safe_files.read_npz(path, members=["leaf_000", "leaf_001"])
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("notes.txt", "hello")
    with pytest.raises(QlearnError, match="'notes.txt', which is not a .npy array"):
        safe_files.read_npz(path)


def test_msgpack_of_other_shapes_or_nan_is_refused(tmp_path):
    from flax import serialization

    template = {"w": np.zeros((2, 2), np.float32)}
    path = tmp_path / "params.msgpack"
    path.write_bytes(serialization.to_bytes({"w": np.zeros((3, 2), np.float32)}))
    with pytest.raises(QlearnError, match="shape"):
        safe_files.read_msgpack(path, template=template)
    path.write_bytes(serialization.to_bytes({"w": np.full((2, 2), np.nan, np.float32)}))
    with pytest.raises(QlearnError, match="NaN or infinite parameters"):
        safe_files.read_msgpack(path, template=template)
    with pytest.raises(QlearnError, match="more than"):
        safe_files.read_msgpack(path, max_bytes=10)


def test_csv_columns_and_numbers_are_checked(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("action,reward\n0,1\n1,click\n")
    with pytest.raises(QlearnError, match="has 'click' in row 1 of 'reward', where a number is required"):
        safe_files.read_csv(path, numeric=["reward"], what="log")
    with pytest.raises(QlearnError, match="has no 'propensity' column"):
        safe_files.read_csv(path, columns=["propensity"], what="log")


def test_a_fifo_a_folder_and_a_missing_file_do_not_block(tmp_path):
    fifo = tmp_path / "run.json"
    os.mkfifo(fifo)  # opening a FIFO for reading would block until a writer comes
    for path in (fifo, tmp_path, tmp_path / "missing.json"):
        error = call_within(SECONDS, safe_files.read_json, path, what="run record")["error"]
        assert isinstance(error, QlearnError), error
