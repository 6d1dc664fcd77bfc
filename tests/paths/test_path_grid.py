"""The path grid (issue 17): every algo x every env family x {train, evaluate, resume after a stop,
load and act on Gymnasium's env, watch to a GIF}, from Python (`qlearn.run`, `qlearn.load`, ...)
and from the `qlearn` command, at tiny budgets.

Each cell states its outcome (`grid_table.expected`): it runs through, or it refuses in one
sentence matching a pattern (`QlearnError` from Python, exit status 2 and one line on stderr from
the command). A traceback anywhere, a cell that refuses where it should run, or one that runs or
refuses otherwise where it should refuse, fails. The quick loop trains the random agent on every
family and checks every refusal (`quick_first`); the rest is slow: the other Python cells, and the
command's cells in subprocesses, for one tabular rule and one deep agent (`COMMAND_ALGOS`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import qlearn
import qlearn.watch
from qlearn.agents.algos import ALGOS, CONTINUOUS_ALGOS
from qlearn.errors import QlearnError, RunInterrupted

import grid_table
import path_envs
from grid_table import FAMILIES, assert_one_sentence, cells, expected, kind_of_algo

path_envs.register()

LAUNCHER = Path(__file__).with_name("qlearn_with_path_envs.py")
# Each env family's episodes end within this many steps (MountainCarContinuous's 999 would make
# every cell spend seconds stepping Gymnasium).
MAX_EPISODE_STEPS = 30


# The deep algos with a replay buffer to make small (chapter 5's Q-network and PQN have none).
REPLAYING = ("dqn", *CONTINUOUS_ALGOS)


def budget(algo: str) -> dict:
    """The tiny budget of a Python cell (two seeds, a few episodes or a few hundred steps)."""
    if kind_of_algo(algo) not in ("deep", "continuous"):
        return {"episodes": 6, "seeds": 2, "eval_episodes": 2, "chunk_steps": 64}
    small = {"learning_starts": 40, "buffer_size": 400, "batch_size": 16, "hidden": (16,)} if algo in REPLAYING else {}
    return {"steps": 160, "episodes": 1000, "seeds": 2, "eval_episodes": 2, "eval_every": 80, "solve_episodes": 2,
            "dqn": small}


def flags(algo: str) -> list[str]:
    """The same budget as command-line flags."""
    if kind_of_algo(algo) not in ("deep", "continuous"):
        return ["--episodes", "6", "--seeds", "2", "--eval-episodes", "2", "--chunk-steps", "64"]
    small = ["--learning-starts", "40", "--buffer-size", "400", "--batch-size", "16", "--hidden", "16"] \
        if algo in REPLAYING else []
    return ["--steps", "160", "--seeds", "2", "--eval-episodes", "2", "--eval-every", "80", "--solve-episodes", "2", *small]


def python_run(algo: str, name: str, out: Path, **options):
    family = FAMILIES[name]
    return qlearn.run(env=family.env, algo=algo, env_kwargs={"max_episode_steps": MAX_EPISODE_STEPS},
                      wrappers=list(family.wrappers), out=out, progress=False, **budget(algo), **options)


def refused_or_ran(call, pattern: str | None):
    """`call()`'s value where the cell runs; where it must refuse, None after checking its sentence."""
    if pattern is None:
        return call()
    with pytest.raises(QlearnError) as refusal:
        call()
    assert not isinstance(refusal.value, RunInterrupted)
    assert_one_sentence(str(refusal.value), pattern)
    return None


def stopped_run(algo: str, name: str, out: Path) -> Path:
    """A run stopped after its first chunk as Ctrl-C stops one: its checkpoint saved, status running."""
    def ctrl_c(result):
        raise KeyboardInterrupt

    with pytest.raises(RunInterrupted):
        python_run(algo, name, out, on_chunk=ctrl_c)
    assert json.loads((out / "run.json").read_text())["status"] == "running"
    return out


@pytest.fixture(scope="module")
def python_runs(tmp_path_factory):
    """`folder(algo, family)`: a finished Python run of the cell's algo and family (trained once)."""
    root, folders = tmp_path_factory.mktemp("python-runs"), {}

    def folder(algo: str, name: str) -> Path:
        if (algo, name) not in folders:
            folders[algo, name] = python_run(algo, name, root / f"{algo}-{name}").path
        return folders[algo, name]

    return folder


def play_on_gymnasium(loaded, env_id: str, steps: int = 12) -> None:
    """Greedy steps of the loaded run on Gymnasium's own env, every action one the env takes."""
    env = gymnasium.make(env_id, max_episode_steps=MAX_EPISODE_STEPS)
    obs, _ = env.reset(seed=0)
    for step in range(steps):
        action = loaded.act(obs, seed=step)
        assert env.action_space.contains(action), (action, env.action_space)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()


# -- Python ------------------------------------------------------------------------------------------
# The quick loop trains the random agent everywhere (issue 17's crash was its evaluation), Q-learning
# on the new host paths, and every refusal (each is a sentence before anything compiles).
QUICK = {("q-learning", "blackjack-tuple"), ("q-learning", "host-discretized")}


def sharing(algo: str, name: str, trained_by: str, *marks):
    """The cell as a pytest param that runs on the same pytest-xdist worker as every other cell
    reading the run its `trained_by` fixture trains for (algo, family), so the run is trained once
    in the suite, not once per worker (`python3 dev.py test` distributes by these groups)."""
    return pytest.param(algo, name, marks=[*marks, pytest.mark.xdist_group(f"paths-{trained_by}-{algo}-{name}")])


def quick_first(algo: str, name: str):
    quick = algo == "random" or (algo, name) in QUICK or expected(algo, FAMILIES[name], "train") is not None
    return sharing(algo, name, "python", *(() if quick else (pytest.mark.slow,)))


@pytest.mark.parametrize("algo,name", [quick_first(a, n) for a, n, op in cells(["train"])])
def test_python_train(algo, name, python_runs):
    pattern = expected(algo, FAMILIES[name], "train")
    folder = refused_or_ran(lambda: python_runs(algo, name), pattern)
    if folder is not None:
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["algo"] == algo and len(summary["eval"]["per_seed_mean_return"]) == 2
        assert np.isfinite(summary["eval"]["mean_return"]) and np.isfinite(summary["random"]["mean_return"])


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", [sharing(a, n, "python") for a, n, op in cells(["evaluate"])])
def test_python_evaluate(algo, name, python_runs):
    report = qlearn.evaluate(qlearn.load(python_runs(algo, name)), episodes=2)
    assert len(report["per_seed_mean_return"]) == 2 and np.isfinite(report["mean_return"])


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", [(a, n) for a, n, op in cells(["resume"])])
def test_python_resume_after_a_stop(algo, name, tmp_path):
    folder = stopped_run(algo, name, tmp_path / "stopped")
    resumed = refused_or_ran(lambda: qlearn.run(resume=folder, progress=False), expected(algo, FAMILIES[name], "resume"))
    status = json.loads((folder / "run.json").read_text())["status"]
    assert status == ("running" if resumed is None else "finished")  # a refused resume keeps the stopped run


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", [sharing(a, n, "python") for a, n, op in cells(["act"])])
def test_python_load_and_act_on_gymnasium(algo, name, python_runs):
    play_on_gymnasium(qlearn.load(python_runs(algo, name)), FAMILIES[name].env)


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", [sharing(a, n, "python") for a, n, op in cells(["watch"])])
def test_python_watch_to_a_gif(algo, name, python_runs, tmp_path):
    gif = tmp_path / "play.gif"
    played = qlearn.watch.play(python_runs(algo, name), gif=gif, max_steps=4, show=None, delay=0)
    assert gif.stat().st_size > 0 and 1 <= played["episodes"][0]["length"] <= 4


# -- the command -------------------------------------------------------------------------------------
# Every algo trains through the command on every family (its flags, wrappers and refusals are the
# command's own code). The other operations (eval, resume, watch) run for one algo of each kind:
# past training the command's code differs by kind, not by rule, and a subprocess costs seconds of
# CPU (every algo for every operation would add minutes to the suite). Issue 17's own command runs
# as it was typed (`test_issue_17s_random_agent_command`).
COMMAND_ALGOS = {"train": ALGOS}
ONE_OF_EACH_KIND = ("q-learning", "random", "dqn", "sac")  # test_the_grid_covers_... checks every kind is here


def command_pairs(operation: str) -> list[tuple[str, str]]:
    algos = COMMAND_ALGOS.get(operation, ONE_OF_EACH_KIND)
    return [(algo, name) for algo, name, _ in cells([operation]) if algo in algos]


def command_cells(operation: str) -> list:
    """The command's cells of `operation`, each grouped with the others that read its trained run."""
    return [sharing(algo, name, "command") for algo, name in command_pairs(operation)]


def qlearn_command(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "COLUMNS": "200"}
    return subprocess.run([sys.executable, str(LAUNCHER), *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env)


def command_outcome(done: subprocess.CompletedProcess, pattern: str | None) -> None:
    """Exit 0 where the cell runs; exit 2 and one sentence matching `pattern` where it refuses."""
    assert "Traceback" not in done.stdout + done.stderr, done.stderr
    if pattern is None:
        assert done.returncode == 0, done.stderr
    else:
        assert done.returncode == 2, (done.returncode, done.stderr)
        assert_one_sentence(done.stderr.removeprefix("Error:").strip(), pattern)


def train_args(algo: str, name: str, out: Path) -> list[str]:
    family = FAMILIES[name]
    return ["train", family.env, "--algo", algo, *family.flags, *flags(algo),
            "--env-arg", f"max_episode_steps={MAX_EPISODE_STEPS}", "--out", out, "--json"]


@pytest.fixture(scope="module")
def command_runs(tmp_path_factory):
    """`folder(algo, family)`: a finished run the command trained (once)."""
    root, folders = tmp_path_factory.mktemp("command-runs"), {}

    def folder(algo: str, name: str) -> Path:
        if (algo, name) not in folders:
            out = root / f"{algo}-{name}"
            command_outcome(qlearn_command(*train_args(algo, name, out)), None)
            folders[algo, name] = out
        return folders[algo, name]

    return folder


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", command_cells("train"))
def test_command_train(algo, name, tmp_path, command_runs):
    pattern = expected(algo, FAMILIES[name], "train")
    if pattern is None:
        summary = json.loads((command_runs(algo, name) / "summary.json").read_text())
        assert summary["algo"] == algo and np.isfinite(summary["eval"]["mean_return"])
    else:
        command_outcome(qlearn_command(*train_args(algo, name, tmp_path / "run")), pattern)
        assert not (tmp_path / "run").exists()  # a refusal before training leaves no folder behind


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", command_cells("evaluate"))
def test_command_eval(algo, name, command_runs):
    done = qlearn_command("eval", command_runs(algo, name), "--episodes", "2", "--json")
    command_outcome(done, None)
    assert np.isfinite(json.loads(done.stdout)["eval"]["mean_return"])


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", command_pairs("resume"))  # trains its own stopped run
def test_command_resume_after_a_stop(algo, name, tmp_path):
    folder = stopped_run(algo, name, tmp_path / "stopped")
    done = qlearn_command("train", FAMILIES[name].env, "--resume", folder, "--json")
    command_outcome(done, expected(algo, FAMILIES[name], "resume"))


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", command_cells("act"))
def test_command_watch_in_the_terminal(algo, name, command_runs):
    done = qlearn_command("watch", command_runs(algo, name), "--delay", "0", "--max-steps", "4")
    command_outcome(done, None)
    assert "step 1" in done.stdout


@pytest.mark.slow
@pytest.mark.parametrize("algo,name", command_cells("watch"))
def test_command_watch_to_a_gif(algo, name, command_runs, tmp_path):
    gif = tmp_path / "play.gif"
    command_outcome(qlearn_command("watch", command_runs(algo, name), "--gif", gif, "--max-steps", "4"), None)
    assert gif.stat().st_size > 0


@pytest.mark.slow
def test_issue_17s_random_agent_command(tmp_path):
    done = qlearn_command("train", "Taxi-v4", "--algo", "random", "--episodes", "200", "--seeds", "4",
                          "--out", tmp_path / "random", "--json")
    command_outcome(done, None)
    summary = json.loads(done.stdout)
    assert summary["eval"]["exact_mean_return"] == pytest.approx(summary["random"]["mean_return"], rel=1e-5)


def test_the_grid_covers_every_algo_family_and_operation():
    covered = {(algo, name) for algo, name, _ in cells()}
    assert covered == {(algo, name) for algo in ALGOS for name in FAMILIES}
    assert {op for *_, op in cells()} == set(grid_table.OPERATIONS)
    # The command trains every algo and runs every other operation for each kind of agent.
    assert {algo for algo, _ in command_pairs("train")} == set(ALGOS)
    assert {kind_of_algo(algo) for algo in ONE_OF_EACH_KIND} == {kind_of_algo(algo) for algo in ALGOS}
    # Every kind of outcome is a real cell: neither the refusals nor the runs are empty sets.
    outcomes = {expected(algo, FAMILIES[name], op) for algo, name, op in cells()}
    assert {None, grid_table.NEEDS_TABLE, grid_table.NEEDS_BINNED_ACTIONS, grid_table.CANNOT_BIN_ACTIONS,
            grid_table.NO_HOST_RESUME} <= outcomes
