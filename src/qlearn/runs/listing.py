"""`qlearn runs`: list every run folder under a root, naming the broken ones instead of failing.

A run.json that is not JSON, not an object, nested too deep, huge, or holds fields of the wrong
type (a list where the config should be) makes its folder "broken": it is left out of the rows
and named, with the reason, in `RunListing.broken`; every other run is listed. A summary.json that
cannot be read only blanks that run's mean return (and is named too). Folders of an overwrite in
progress (`X.partial-<pid>`, `X.old-<pid>`) are not runs and are not listed.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from qlearn.runs.folder import RUN_RECORD, is_sibling_name

MAX_JSON_BYTES = 64 << 20  # a run.json holds one entry per chunk; 64 MiB is far beyond any real run
# The fields a listing shows: where in run.json, and the Python types they may have.
_TEXT, _COUNT = (str, type(None)), (int, type(None))
ROW_FIELDS = {"env": ("config", "env", _TEXT), "algo": ("config", "algo", _TEXT),
              "seeds": ("config", "seeds", _COUNT), "episodes": ("config", "episodes", _COUNT),
              "status": (None, "status", _TEXT), "created": (None, "created", _TEXT)}


@dataclasses.dataclass
class RunListing:
    """The runs under a root.

    Attributes:
        rows: one dict per run, newest first (run_dir, env, algo, seeds, episodes, status,
            created, settings: the algo and its key hyperparameters as a short phrase,
            mean_return, modified: run.json's mtime in seconds since the epoch).
        broken: one sentence per folder that was skipped or shown incomplete, naming it.
    """

    rows: list[dict[str, Any]]
    broken: list[str]


def list_runs(root: Path) -> RunListing:
    """Every run folder directly under `root` (one with a run.json), newest first."""
    root = Path(root)
    rows, broken = [], []
    try:
        folders = sorted(path for path in root.iterdir() if not is_sibling_name(path.name)) if root.is_dir() else []
    except OSError as error:
        return RunListing([], [f"{root} cannot be read ({error.strerror}); no runs listed."])
    for folder in folders:
        if not (folder / RUN_RECORD).exists():
            continue  # not a run folder (a user's own, or a run interrupted before its first save)
        try:
            row = _row(folder)
        except _Broken as problem:
            broken.append(f"{folder} is skipped: {problem}.")
            continue
        summary_problem = row.pop("summary_problem")
        if summary_problem:
            broken.append(f"{folder} is listed without its mean return: {summary_problem}.")
        rows.append(row)
    rows.sort(key=lambda r: r["modified"], reverse=True)
    return RunListing(rows, broken)


def read_record(path: Path) -> dict[str, Any]:
    """run.json of the run folder `path`, or one sentence for a missing, damaged or foreign folder
    (read through `qlearn.runs.safe_files`: size, UTF-8, JSON, depth and type checked)."""
    from qlearn.errors import QlearnError
    from qlearn.runs.safe_files import read_json

    path = Path(path)
    if not path.is_dir():
        raise QlearnError(f"{path} is not a folder; give the path of a run folder (see `qlearn runs`).")
    record_path = path / RUN_RECORD
    if not record_path.is_file():
        raise QlearnError(f"{path} is not a qlearn run folder (it has no {RUN_RECORD}); see `qlearn runs` for runs.")
    record = read_json(record_path, max_bytes=MAX_JSON_BYTES, what="run record", expect=dict,
                       hint="the run folder is damaged")
    if record.get("kind") != "qlearn-run" or not isinstance(record.get("config"), dict):
        raise QlearnError(f"{record_path} is not a qlearn run record; was this folder written by qlearn?")
    named = {key: record["config"].get(key) for key in ("env", "algo")}
    missing = [key for key, value in named.items() if not isinstance(value, str)]
    if missing:  # without them the config's defaults would stand in for the run's own
        raise QlearnError(f"{record_path} has no {missing[0]} name in its config (qlearn always writes one); "
                          "the run folder is damaged.")
    return record


class _Broken(Exception):
    """Why one folder cannot be listed (a phrase)."""


def _row(folder: Path) -> dict[str, Any]:
    record_path = folder / RUN_RECORD
    record = read_json_object(record_path)
    if record.get("kind") != "qlearn-run":
        raise _Broken(f"{RUN_RECORD} is not a qlearn run record")
    config = record.get("config")
    if not isinstance(config, dict):
        raise _Broken(f"{RUN_RECORD} has a config of type {type(config).__name__}, not an object")
    row = {"run_dir": str(folder)}
    for name, (section, key, types) in ROW_FIELDS.items():
        value = (config if section else record).get(key)
        if not isinstance(value, types) or isinstance(value, bool):
            raise _Broken(f"{RUN_RECORD}'s {key!r} is a {type(value).__name__}, which qlearn never writes")
        row[name] = value
    row["settings"] = settings_phrase(config)
    row["mean_return"], row["summary_problem"] = _mean_return(folder / "summary.json")
    try:
        row["modified"] = record_path.stat().st_mtime
    except OSError as error:
        raise _Broken(f"{RUN_RECORD} cannot be read ({error.strerror})") from None
    return row


# The hyperparameters that tell two runs of one algo apart, as a listing shows them.
TABULAR_SETTINGS = ("alpha", "gamma", "epsilon")


def settings_phrase(config: dict[str, Any]) -> str:
    """The algo and its key hyperparameters, e.g. "q-learning alpha 0.1 gamma 0.9 epsilon 0.1",
    "dqn preset cartpole" or "dqn lr 0.001"; a value of a type qlearn never writes is left out."""
    algo = str(config.get("algo"))
    if isinstance(config.get("preset"), str):
        return f"{algo} preset {config['preset']}"
    dqn = config.get("dqn")
    if isinstance(dqn, dict):
        rate = _number_text(dqn.get("learning_rate"))
        return algo if rate is None else f"{algo} lr {rate}"
    if algo == "random":
        return algo
    parts = [f"{name} {text}" for name in TABULAR_SETTINGS if (text := _number_text(config.get(name))) is not None]
    if config.get("epsilon_decay") is not None:
        parts.append("decaying")
    return " ".join([algo, *parts])


def _number_text(value) -> str | None:
    """0.1 -> "0.1", a grid [0.1, 0.5] -> "0.1,0.5"; None for anything else."""
    values = value if isinstance(value, list) else [value]
    if not values or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return None
    return ",".join(f"{v:g}" for v in values)


def _mean_return(path: Path) -> tuple[float | None, str | None]:
    """summary.json's eval.mean_return (None when the run has none), and what was wrong, if anything."""
    if not path.exists():
        return None, None
    try:
        summary = read_json_object(path)
    except _Broken as problem:
        return None, str(problem)
    evaluation = summary.get("eval")
    value = evaluation.get("mean_return") if isinstance(evaluation, dict) else None
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
        return value, None
    return None, f"summary.json's mean_return is a {type(value).__name__}, not a number"


def read_json_object(path: Path, limit: int | None = None) -> dict[str, Any]:
    """The JSON object in `path`, or `_Broken` saying why not (size checked before reading;
    `limit` in bytes, default MAX_JSON_BYTES)."""
    limit = MAX_JSON_BYTES if limit is None else limit
    try:
        size = path.stat().st_size
        if size > limit:
            raise _Broken(f"{path.name} is {size:,} bytes, more than a run ever writes ({limit:,})")
        data = json.loads(path.read_bytes())
    except OSError as error:
        raise _Broken(f"{path.name} cannot be read ({error.strerror})") from None
    except RecursionError:
        raise _Broken(f"{path.name} is nested too deeply to be a run's file") from None
    except ValueError as error:  # not JSON, or not UTF-8
        raise _Broken(f"{path.name} is not valid JSON ({error})") from None
    if not isinstance(data, dict):
        raise _Broken(f"{path.name} holds a JSON {type(data).__name__}, not an object")
    return data
