"""The CLI's jax-free stand-ins (`qlearn.cli._api`) say what the library says."""

from __future__ import annotations

import json

import pytest

from qlearn import agents, exploration, runs
from qlearn.agents.tabular import RULES
from qlearn.cli import _api
from qlearn.envs import registry
from qlearn.errors import QlearnError


def test_algos_explorations_and_env_ids_match_the_library():
    assert _api.ALGOS == agents.ALGOS and _api.DEEP_ALGOS == agents.DEEP_ALGOS
    assert _api.TUNABLE_ALGOS == (*RULES, *agents.DEEP_ALGOS)  # the deep agents tune too
    assert _api.EXPLORATIONS == exploration.STRATEGIES and _api.TIE_BREAKS == exploration.TIE_BREAKS
    assert _api.ENV_ALIASES == registry.ALIASES and _api.NATIVE_ENV_IDS == registry.native_ids()


@pytest.mark.parametrize("env_id", ["Taxy-v3", "FrozenLake-v9", "Nothing-v0"])
def test_an_unknown_env_id_gets_the_sentence_make_gives(env_id):
    with pytest.raises(QlearnError) as ours:
        _api.check_env_id(env_id)
    with pytest.raises(QlearnError) as library:
        registry.make(env_id)
    assert str(ours.value) == str(library.value)
    for known in ("Taxi-v3", "Taxi-v4", "MountainCar-v0"):
        _api.check_env_id(known)


def run_folder(root, name, record, summary=None):
    folder = root / name
    folder.mkdir()
    (folder / "run.json").write_text(record if isinstance(record, str) else json.dumps(record))
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_run_records_are_read_and_listed_as_the_library_does(tmp_path):
    config = {"env": "Taxi-v4", "algo": "sarsa", "seeds": 2, "episodes": 10}
    run_folder(tmp_path, "a", {"kind": "qlearn-run", "config": config, "status": "finished"},
               {"eval": {"mean_return": 7.5}})
    run_folder(tmp_path, "b", {"kind": "qlearn-run", "config": config, "status": "running"})
    run_folder(tmp_path, "c", "{not json")
    run_folder(tmp_path, "d", {"kind": "other"})
    (tmp_path / "e").mkdir()
    drop = [{k: v for k, v in row.items() if k != "modified"} for row in _api.list_runs(tmp_path).rows]
    assert drop == [{k: v for k, v in row.items() if k != "modified"} for row in runs.list_runs(tmp_path)]
    assert {row["run_dir"][-1] for row in drop} == {"a", "b"}
    for name in ("c", "d", "e", "missing"):
        with pytest.raises(QlearnError) as ours:
            _api.read_record(tmp_path / name)
        with pytest.raises(QlearnError) as library:
            runs.read_record(tmp_path / name)
        assert str(ours.value) == str(library.value)
