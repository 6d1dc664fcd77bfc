"""`tune --overwrite` keeps the old tuning until the new one has finished (issue 14, item 2): it
tunes beside the old folder and swaps only once tune.json is written, as `train --overwrite` does."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import qlearn.tune.search as search
from qlearn.errors import QlearnError, RunInterrupted
from qlearn.tune import tune

TINY = dict(seeds=2, episodes=50, eval_episodes=5)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def beside(folder: Path) -> list[str]:
    """What lies next to the tuning folder (a partial or old folder, or a lock, would be a leftover)."""
    return sorted(p.name for p in folder.parent.iterdir() if p != folder)


@pytest.fixture
def old_tuning(tmp_path) -> Path:
    out = tmp_path / "tune"
    tune("FrozenLake-v1", "q-learning", {"alpha": [0.1, 0.5, 0.9]}, out=out, **TINY)
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["trial-000", "trial-001", "trial-002"]
    return out


def test_an_overwrite_that_fails_late_leaves_the_old_tuning_byte_for_byte(old_tuning, monkeypatch):
    # The issue: the old trials' files were deleted (and rewritten) before the new tuning had succeeded.
    before = snapshot(old_tuning)

    def fail(*args, **kwargs):  # after every trial is trained and saved, before tune.json
        raise RuntimeError("out of memory while ranking")

    monkeypatch.setattr(search, "rank", fail)
    with pytest.raises(RuntimeError, match="out of memory"):
        tune("FrozenLake-v1", "q-learning", {"alpha": [0.2, 0.7]}, out=old_tuning, overwrite=True, **TINY)
    assert snapshot(old_tuning) == before
    assert beside(old_tuning) == []


def test_a_finished_overwrite_replaces_the_old_tuning_whole(old_tuning):
    result = tune("FrozenLake-v1", "q-learning", {"alpha": [0.2, 0.7]}, out=old_tuning, overwrite=True, **TINY)
    assert sorted(p.name for p in old_tuning.iterdir() if p.is_dir()) == ["trial-000", "trial-001"]  # no stray trial-002
    record = json.loads((old_tuning / "tune.json").read_text())
    assert sorted(t["params"]["alpha"] for t in record["trials"]) == [0.2, 0.7]
    assert record["out"] == str(old_tuning) == result.out
    # Each trial names the folder it ended up in, not the one it was written in beside the old tuning.
    for trial in record["trials"]:
        assert Path(trial["run_dir"]).parent == old_tuning
        summary = json.loads((Path(trial["run_dir"]) / "summary.json").read_text())
        assert summary["run_dir"] == trial["run_dir"]
    assert beside(old_tuning) == []


def test_overwrite_refuses_a_folder_that_is_not_a_tuning(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(QlearnError, match="no tune.json, so it is not a qlearn tuning"):
        tune("FrozenLake-v1", "q-learning", {"alpha": [0.1]}, out=mine, overwrite=True, **TINY)
    assert snapshot(mine) == {"thesis.tex": b"precious"} and beside(mine) == []


def press_ctrl_c(*args, **kwargs):
    raise KeyboardInterrupt


def test_ctrl_c_after_the_trials_says_which_are_saved_and_that_the_tuning_is_unfinished(tmp_path, monkeypatch):
    monkeypatch.setattr(search, "rank", press_ctrl_c)  # every trial saved, tune.json not yet written
    out = tmp_path / "tune"
    with pytest.raises(RunInterrupted) as raised:
        tune("FrozenLake-v1", "q-learning", {"alpha": [0.1, 0.5, 0.9]}, out=out, **TINY)
    sentence = str(raised.value)
    assert "3 finished trials (trial-000, trial-001, trial-002) are saved" in sentence and "no tune.json" in sentence
    assert all((out / f"trial-00{i}" / "summary.json").is_file() for i in range(3))
    assert not (out / "tune.json").exists() and beside(out) == []  # no lock or partial folder left


def test_ctrl_c_before_any_trial_removes_the_new_folder_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(search, "run_programs", press_ctrl_c)
    out = tmp_path / "tune"
    with pytest.raises(RunInterrupted, match="before any trial finished; nothing was saved, so .* was removed"):
        tune("FrozenLake-v1", "q-learning", {"alpha": [0.1, 0.5]}, out=out, **TINY)
    assert not out.exists() and beside(out) == []


def test_ctrl_c_during_an_overwrite_keeps_the_previous_tuning(old_tuning, monkeypatch):
    before = snapshot(old_tuning)
    monkeypatch.setattr(search, "rank", press_ctrl_c)
    with pytest.raises(RunInterrupted, match="new tuning was discarded and .* still holds the previous one"):
        tune("FrozenLake-v1", "q-learning", {"alpha": [0.2, 0.4]}, out=old_tuning, overwrite=True, **TINY)
    assert snapshot(old_tuning) == before and beside(old_tuning) == []


def test_qlearn_tune_prints_the_sentence_and_exits_130_on_ctrl_c(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from qlearn.cli import app

    monkeypatch.setattr(search, "rank", press_ctrl_c)
    out = tmp_path / "tune"
    result = CliRunner().invoke(app, ["tune", "FrozenLake-v1", "--grid", "alpha=0.1,0.5", "--seeds", "2",
                                      "--episodes", "50", "--eval-episodes", "5", "--out", str(out)])
    assert result.exit_code == 130, result.output
    assert "2 finished trials" in result.output and "Traceback" not in result.output
