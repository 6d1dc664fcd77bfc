"""`qlearn runs` lists the rest when one run folder is broken, and names it (issue 14, item 9)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from qlearn import runs
from qlearn.runs.listing import list_runs, settings_phrase


def write_run(root: Path, name: str, mtime: float, mean_return=1.5, record: dict | None = None) -> Path:
    folder = root / name
    folder.mkdir(parents=True)
    record = record or {"kind": "qlearn-run", "status": "finished", "created": "2025-01-01T00:00:00",
                        "config": {"env": "Taxi-v4", "algo": "q-learning", "seeds": 4, "episodes": 100}}
    (folder / "run.json").write_text(json.dumps(record))
    (folder / "summary.json").write_text(json.dumps({"eval": {"mean_return": mean_return}}))
    os.utime(folder / "run.json", (mtime, mtime))
    return folder


GOOD = {"kind": "qlearn-run", "status": "running", "config": {"env": "FrozenLake-v1", "algo": "sarsa"}}
BROKEN_RECORDS = {
    "config is a list": ('{"kind": "qlearn-run", "config": ["Taxi-v4"]}', "config of type list"),
    "config is a string": ('{"kind": "qlearn-run", "config": "Taxi-v4"}', "config of type str"),
    "not json": ('{"kind": "qlearn-run", "con', "is not valid JSON"),
    "empty": ("", "is not valid JSON"),
    "a list": ("[1, 2]", "holds a JSON list, not an object"),
    "deep": ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    "not utf-8": (b"\xff\xfe{".decode("latin-1"), "is not valid JSON"),
    "seeds is text": ('{"kind": "qlearn-run", "config": {"env": "Taxi-v4", "seeds": "four"}}', "'seeds' is a str"),
    "env is a dict": ('{"kind": "qlearn-run", "config": {"env": {}}}', "'env' is a dict"),
    "foreign": ('{"kind": "something-else", "config": {}}', "not a qlearn run record"),
}


@pytest.mark.parametrize("case", BROKEN_RECORDS)
def test_one_broken_run_json_is_named_and_the_others_are_listed(tmp_path, case):
    text, reason = BROKEN_RECORDS[case]
    write_run(tmp_path, "older", mtime=1_000)
    write_run(tmp_path, "newer", mtime=2_000, record=GOOD)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "run.json").write_bytes(text.encode("latin-1"))
    listing = list_runs(tmp_path)
    assert [row["run_dir"] for row in listing.rows] == [str(tmp_path / "newer"), str(tmp_path / "older")]
    assert len(listing.broken) == 1 and listing.broken[0].startswith(f"{broken} is skipped: ")
    assert reason in listing.broken[0]


def test_runs_list_runs_lists_the_others_of_the_same_folder(tmp_path):
    """The failure this replaces: one config that is not an object hid every run (AttributeError)."""
    write_run(tmp_path, "good", mtime=1_000)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "run.json").write_text('{"kind": "qlearn-run", "config": ["Taxi-v4"]}')
    assert [row["env"] for row in runs.list_runs(tmp_path)] == ["Taxi-v4"]
    assert [row["env"] for row in list_runs(tmp_path).rows] == ["Taxi-v4"]


def test_rows_hold_what_the_runs_table_shows_newest_first(tmp_path):
    write_run(tmp_path, "a", mtime=1_000, mean_return=-3.25)
    write_run(tmp_path, "b", mtime=2_000, record=GOOD, mean_return=None)
    (tmp_path / "not-a-run").mkdir()
    (tmp_path / "a-file.txt").write_text("x")
    listing = list_runs(tmp_path)
    assert listing.broken == []
    assert listing.rows == [
        {"run_dir": str(tmp_path / "b"), "env": "FrozenLake-v1", "algo": "sarsa", "seeds": None, "episodes": None,
         "status": "running", "created": None, "settings": "sarsa", "mean_return": None, "modified": 2_000},
        {"run_dir": str(tmp_path / "a"), "env": "Taxi-v4", "algo": "q-learning", "seeds": 4, "episodes": 100,
         "status": "finished", "created": "2025-01-01T00:00:00", "settings": "q-learning", "mean_return": -3.25,
         "modified": 1_000}]


@pytest.mark.parametrize("config, phrase", [
    ({"algo": "q-learning", "alpha": 0.1, "gamma": 0.99, "epsilon": 0.1}, "q-learning alpha 0.1 gamma 0.99 epsilon 0.1"),
    ({"algo": "sarsa", "alpha": [0.1, 0.5], "gamma": 0.9, "epsilon": 1, "epsilon_decay": 0.999},
     "sarsa alpha 0.1,0.5 gamma 0.9 epsilon 1 decaying"),
    ({"algo": "dqn", "preset": "cartpole", "dqn": {"learning_rate": 0.001}}, "dqn preset cartpole"),
    ({"algo": "dqn", "dqn": {"learning_rate": 0.00025}}, "dqn lr 0.00025"),
    ({"algo": "random", "alpha": 0.1}, "random"),
    ({"algo": "q-learning", "alpha": "lots", "gamma": True, "epsilon": [0.1, None]}, "q-learning"),  # not ours: left out
])
def test_the_settings_phrase_tells_runs_of_one_algo_apart(config, phrase):
    assert settings_phrase(config) == phrase


@pytest.mark.parametrize("summary, problem", [("{trunc", "summary.json is not valid JSON"),
                                              ('{"eval": {"mean_return": "high"}}', "mean_return is a str"),
                                              ("[]", "holds a JSON list")])
def test_a_broken_summary_only_blanks_the_mean_return(tmp_path, summary, problem):
    folder = write_run(tmp_path, "run", mtime=1_000)
    (folder / "summary.json").write_text(summary)
    listing = list_runs(tmp_path)
    assert [row["mean_return"] for row in listing.rows] == [None]
    assert listing.broken == [f"{folder} is listed without its mean return: {listing.broken[0].split(': ', 1)[1]}"]
    assert problem in listing.broken[0]


def test_a_huge_run_json_is_refused_without_reading_it(tmp_path, monkeypatch):
    import qlearn.runs.listing as run_listing

    monkeypatch.setattr(run_listing, "MAX_JSON_BYTES", 100)
    folder = write_run(tmp_path, "run", mtime=1_000)
    with open(folder / "run.json", "a") as file:
        file.write(" " * 200)
    assert "more than a run ever writes" in list_runs(tmp_path).broken[0]


def test_overwrite_folders_in_progress_are_not_runs_and_a_missing_root_is_empty(tmp_path):
    write_run(tmp_path, "X", mtime=1_000)
    write_run(tmp_path, "X.partial-123", mtime=2_000)
    write_run(tmp_path, "X.old-77", mtime=3_000)
    assert [row["run_dir"] for row in list_runs(tmp_path).rows] == [str(tmp_path / "X")]
    assert list_runs(tmp_path / "nowhere").rows == []
