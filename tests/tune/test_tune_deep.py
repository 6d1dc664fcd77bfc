"""Tuning the deep agents: their numbers are vmapped axes of ONE program, their layer sizes one
program each; Optuna without a grid searches the algo's documented default space.

"One program" is counted where the driver builds it: every call of `compile_chunk` is one chunk
program (a grid split into structures calls it once per structure).
"""

import json

import pytest
from typer.testing import CliRunner

import qlearn
import qlearn.training.driver as driver
from qlearn.cli import app
from qlearn.errors import QlearnError
from qlearn.tune import tune
from qlearn.tune.space import DEFAULT_SPACES, Range, parse_grid, validate_space

runner = CliRunner()
# A short CartPole DQN: a small network and buffer, one chunk, a few evaluation episodes.
TINY_DQN = ["--steps", "2000", "--seeds", "2", "--hidden", "16", "--buffer-size", "1000", "--batch-size", "32",
            "--learning-starts", "100", "--solve-episodes", "3", "--eval-episodes", "5"]


@pytest.fixture
def chunk_programs(monkeypatch) -> list[int]:
    """The number of lanes of each chunk program the driver compiles, in order."""
    programs = []
    original = driver.compile_chunk

    def counting(env, agent, kind, episodes, chunk_steps, lanes, *args, **kwargs):
        programs.append(int(lanes.episodes_done.shape[0]))
        return original(env, agent, kind, episodes, chunk_steps, lanes, *args, **kwargs)

    monkeypatch.setattr(driver, "compile_chunk", counting)
    return programs


@pytest.mark.slow  # ~25 s of CPU: a DQN's chunk and evaluation programs compile
def test_a_dqn_grid_of_learning_rate_and_gamma_on_cartpole_is_one_program(chunk_programs, tmp_path):
    out = tmp_path / "dqn"
    done = runner.invoke(app, ["tune", "CartPole-v1", "--algo", "dqn", "--grid", "learning_rate=1e-3,3e-3",
                               "gamma=0.9,0.99", *TINY_DQN, "--out", str(out), "--json"])
    assert done.exit_code == 0, done.output
    assert chunk_programs == [4 * 2]  # one program: 4 configs x 2 seeds as its lanes
    data = json.loads((out / "tune.json").read_text())
    assert data["algo"] == "dqn" and data["space_source"] == "given" and data["programs"] == 1
    assert data["space"] == {"learning_rate": [1e-3, 3e-3], "gamma": [0.9, 0.99]}
    trials = data["trials"]
    assert sorted((t["params"]["learning_rate"], t["params"]["gamma"]) for t in trials) == [
        (1e-3, 0.9), (1e-3, 0.99), (3e-3, 0.9), (3e-3, 0.99)]
    assert [t["iqm"] for t in trials] == sorted((t["iqm"] for t in trials), reverse=True)
    assert data["best"] == trials[0]
    for trial in trials:  # each trial is a run folder of its own config, written by the run code
        loaded = qlearn.load(trial["run_dir"])
        assert loaded.config.dqn.learning_rate == trial["params"]["learning_rate"]
        assert loaded.config.gamma == trial["params"]["gamma"] and loaded.config.seeds == 2
        summary = json.loads((out / f"trial-{trial['number']:03d}" / "summary.json").read_text())
        assert summary["tune"]["iqm"] == trial["iqm"] and summary["tune"]["trials_in_program"] == 4
        assert len(summary["best_eval_return"]) == 2  # the deep run's own keys, its 2 lanes sliced out


@pytest.mark.slow  # two DQN programs compile
def test_a_hidden_grid_is_one_program_per_layout_and_lists_the_layout(chunk_programs, tmp_path):
    result = tune("CartPole-v1", "dqn", {"hidden": [(8,), (16, 16)], "learning_rate": [1e-3, 1e-2]}, seeds=2,
                  episodes=500, steps=500, epsilon=1.0, epsilon_min=0.05, buffer_size=500, batch_size=16,
                  learning_starts=100, solve_episodes=2, eval_episodes=2, out=tmp_path / "hidden")
    assert chunk_programs == [2 * 2, 2 * 2]  # each layout: its 2 learning rates x 2 seeds
    assert result.info["programs"] == 2
    by_number = sorted(result.trials, key=lambda t: t.number)
    assert [(t.params["hidden"], t.params["learning_rate"]) for t in by_number] == [
        ((8,), 1e-3), ((8,), 1e-2), ((16, 16), 1e-3), ((16, 16), 1e-2)]
    for trial in by_number:
        config = qlearn.load(trial.run_dir).config
        assert config.dqn.hidden == trial.params["hidden"] and config.dqn.learning_rate == trial.params["learning_rate"]


def test_optuna_without_a_grid_searches_the_default_space_on_frozenlake(tmp_path):
    pytest.importorskip("optuna", reason="Optuna is not installed (pip install 'qlearn[tune]')")
    out = tmp_path / "optuna"
    done = runner.invoke(app, ["tune", "FrozenLake-v1", "--backend", "optuna", "--trials", "3", "--seeds", "2",
                               "--episodes", "200", "--eval-episodes", "5", "--out", str(out), "--json"])
    assert done.exit_code == 0, done.output
    data = json.loads((out / "tune.json").read_text())
    default = DEFAULT_SPACES["tabular"]
    assert data["space_source"] == "default"
    assert data["space"] == {k: (str(v) if isinstance(v, Range) else v) for k, v in default.items()}
    assert len(data["trials"]) == 3
    for trial in data["trials"]:
        assert set(trial["params"]) == set(default)
        assert 0.01 <= trial["params"]["alpha"] <= 1.0 and trial["params"]["gamma"] in default["gamma"]
        assert 0.01 <= trial["params"]["epsilon"] <= 0.5


def test_every_default_space_is_a_valid_space_of_its_algo():
    for algo in ("q-learning", "q-network", "dqn"):
        space = DEFAULT_SPACES["tabular" if algo == "q-learning" else algo]
        assert validate_space(space, algo) == space


def test_deep_space_values_are_typed():
    space = validate_space(parse_grid(["hidden=64x64,32", "dueling=true,false", "target_update=100,500",
                                       "learning_rate=1e-4:1e-2:log"]), "dqn")
    assert space["hidden"] == [(64, 64), (32,)] and space["dueling"] == [True, False]
    assert space["target_update"] == [100, 500] and all(isinstance(v, int) for v in space["target_update"])
    assert space["learning_rate"] == Range(1e-4, 1e-2, log=True)


@pytest.mark.parametrize("algo, grid, words", [
    ("dqn", {"alpha": [0.1]}, "Unknown hyperparameter 'alpha'; the tunable ones are gamma, epsilon"),
    ("q-learning", {"learning_rate": [0.1]}, "initial_q (for q-learning)"),
    ("dqn", {"hidden": "32:64"}, "hidden shapes the compiled program, so it takes a list of choices"),
    ("dqn", {"target_update": [0.5]}, "target_update counts steps, so its values must be whole numbers"),
    ("dqn", {"tau": [0.0]}, "tau=0.0 is outside its allowed range (0, 1]"),
    ("dqn", {"dueling": ["maybe"]}, "dueling=['maybe'] is not a list of dueling values"),
    ("dqn", {"batch_size": [64]}, "batch_size 64 is larger than buffer_size 32"),
])
def test_bad_deep_spaces_are_refused_in_one_sentence(algo, grid, words, tmp_path):
    fixed = {"buffer_size": 32} if "batch_size" in grid else {}
    with pytest.raises(QlearnError) as error:
        tune("CartPole-v1", algo, grid, out=tmp_path / "out", **fixed)
    assert words in str(error.value)
    assert not (tmp_path / "out").exists()


def test_a_run_folder_refuses_a_structural_grid_in_one_sentence(tmp_path):
    with pytest.raises(QlearnError, match="makes one program per value, and a run folder holds one"):
        qlearn.run(env="CartPole-v1", algo="dqn", steps=100, hidden=[(8,), (16,)], out=tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
