"""Atomic files: JSON, .npy and .npz written through a temporary file in the same folder and a rename,
so a process killed at any moment leaves the previous version of each file whole."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from qlearn.runs.storage import atomic_write  # the one implementation (a full disk leaves the old file whole)


def write_json(path: Path, data: Any) -> None:
    atomic_write(path, lambda f: json.dump(data, f, indent=2, default=json_default))


def json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    if hasattr(value, "to_dict"):  # qlearn's report and summary dataclasses
        return value.to_dict()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def write_npy(path: Path, array: np.ndarray) -> None:
    atomic_write(path, lambda f: np.save(f, array), mode="wb")


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    atomic_write(path, lambda f: np.savez(f, **arrays), mode="wb")
