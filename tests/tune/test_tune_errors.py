"""Bad tuning input: one sentence, nothing trained (the command line's: tests/cli/test_tune_cli.py)."""

import sys

import pytest

from qlearn.errors import QlearnError
from qlearn.tune import tune


@pytest.mark.parametrize("grid, words", [
    ({"alpha": [0.1, 1.5]}, "alpha=1.5 is outside its allowed range [0, 1]"),
    ({"gamma": [-0.1]}, "gamma=-0.1 is outside its allowed range [0, 1]"),
    ({"epsilon_decay": [0.0]}, "epsilon_decay=0.0 is outside its allowed range (0, 1]"),
    ({"alpha": "0.5:2.0"}, "alpha=2.0 is outside"),
    ({"temperature": [0]}, "temperature=0 is outside"),
    ({"beta": [0.1]}, "Unknown hyperparameter 'beta'; the tunable ones are alpha, gamma, epsilon"),
    ({"alpha": "0.1:0.9"}, "is a range; a grid needs lists"),
    ({"alpha": "0.9:0.1"}, "empty range"),
    ({}, "search space is empty"),
])
def test_bad_spaces_are_refused_in_one_sentence(grid, words, tmp_path):
    with pytest.raises(QlearnError, match=None) as error:
        tune("Taxi-v4", "q-learning", grid, out=tmp_path / "out")
    assert words in str(error.value)
    assert str(error.value).replace("e.g. ", "").count(". ") == 0 and str(error.value).endswith(".")
    assert not (tmp_path / "out").exists()


def test_bad_metric_backend_and_search(tmp_path):
    for kwargs, words in [({"metric": "speed"}, "Unknown metric 'speed'"), ({"backend": "dask"}, "Unknown backend"),
                          ({"search": "bayes"}, "Unknown search")]:
        with pytest.raises(QlearnError, match=words):
            tune("Taxi-v4", "q-learning", {"alpha": [0.1]}, out=tmp_path / "out", **kwargs)


@pytest.mark.parametrize("module, backend, words", [("optuna", "optuna", "Optuna is not installed; pip install 'qlearn[tune]'."),
                                                     ("ray", "ray", "Ray is not installed; pip install 'qlearn[ray]'.")])
def test_a_missing_extra_says_how_to_install_it(module, backend, words, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    with pytest.raises(QlearnError) as error:
        tune("Taxi-v4", "q-learning", {"alpha": [0.1]}, backend=backend, out=tmp_path / "out")
    assert str(error.value) == words
    assert not (tmp_path / "out").exists()


def test_a_missing_tracker_says_how_to_install_it(monkeypatch, tmp_path):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mlflow" else real(name, *a))
    with pytest.raises(QlearnError, match=r"MLflow is not installed; pip install 'qlearn\[track\]'\."):
        tune("Taxi-v4", "q-learning", {"alpha": [0.1]}, track="mlflow", out=tmp_path / "out")


def test_a_tuning_folder_has_one_writer(tmp_path):
    """While one process holds a tuning folder, a second tune into it is refused naming the holder,
    and nothing of the first is touched; once it is free the tune runs and leaves no lock behind."""
    from qlearn.errors import RunFolderBusy
    from qlearn.runs.folder import RunFolderLock, lock_path

    out = tmp_path / "tune"
    out.mkdir()
    (out / "mine.txt").write_text("the holder's file")
    with RunFolderLock(out):
        with pytest.raises(RunFolderBusy, match=str(__import__("os").getpid())):
            tune("FrozenLake-v1", "q-learning", {"alpha": [0.1, 0.5]}, seeds=2, episodes=50, eval_episodes=5,
                 out=out, overwrite=True)
    assert (out / "mine.txt").read_text() == "the holder's file" and not (out / "tune.json").exists()
    fresh = tmp_path / "fresh"
    result = tune("FrozenLake-v1", "q-learning", {"alpha": [0.1, 0.5]}, seeds=2, episodes=50, eval_episodes=5,
                  out=fresh)
    assert (fresh / "tune.json").is_file() and len(result.trials) == 2
    assert not lock_path(fresh).exists()
