"""What `qlearn train` and `qlearn runs` print, read as a newcomer reads them (issue 17, item 6): at
80 columns, off a terminal, with an old env id and `--profile`. One small training in a real
subprocess serves the tests marked slow; the rest render the tables and lines in process."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rich.console import Console

from qlearn.cli.results import results_table, runs_listing
from qlearn.cli.train import try_next

ROOT = Path(__file__).resolve().parents[2]
WIDTH = 80


def qlearn(*args, cwd: Path) -> subprocess.CompletedProcess:
    """`qlearn ARGS` at 80 columns with stdout and stderr piped (not a terminal)."""
    env = {**os.environ, "COLUMNS": str(WIDTH)}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "qlearn.cli", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=300, env=env)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    """Taxi under its old id, 2 seeds x 400 episodes in chunks of 2,048 steps, with --profile."""
    cwd = tmp_path_factory.mktemp("train-output")
    done = qlearn("train", "Taxi-v2", "--episodes", 400, "--seeds", 2, "--eval-episodes", 20, "--chunk-steps", 2048,
                  "--profile", cwd=cwd)
    assert done.returncode == 0, done.stderr
    return done, cwd


@pytest.mark.slow  # the module's one training, in a subprocess
def test_an_old_id_is_resolved_once_and_the_canonical_one_named_everywhere(trained):
    # The issue: Taxi-v2 named the run folder and the title while `qlearn runs` said Taxi-v4.
    done, cwd = trained
    assert done.stderr.count("Taxi-v2 is Taxi-v4 in Gymnasium; using Taxi-v4.") == 1
    assert "Taxi-v4: random vs trained vs optimum" in done.stdout and "Taxi-v2" not in done.stdout
    [folder] = (cwd / "runs").iterdir()
    assert "Taxi-v4" in folder.name and "v2" not in folder.name
    assert json.loads((folder / "run.json").read_text())["config"]["env"] == "Taxi-v4"


@pytest.mark.slow  # the module's one training, in a subprocess
def test_the_timing_lines_are_the_numbers_of_the_profile_table(trained):
    # The issue: "after 0.00 s compiling" beside a profile of 15.7 s, two clocks for one run.
    done, _ = trained
    line = re.search(r"train (\S+) s, compiling (\S+) s \(compile (\S+) \+ trace (\S+)\), (\S+) s in all\.",
                     done.stdout)
    assert line, done.stdout
    profile = dict(re.findall(r"^(train|compile|trace|total)\s+(\S+)", done.stderr, re.MULTILINE))
    train, compiling, compile_, trace, total = line.groups()
    assert (train, compile_, trace) == (profile["train"], profile["compile"], profile["trace"])
    assert float(compiling) == pytest.approx(float(compile_) + float(trace), abs=0.011)
    assert total == profile["total"]


@pytest.mark.slow  # the module's one training, in a subprocess
def test_off_a_terminal_every_chunk_prints_one_plain_line(trained):
    # The issue: a long run piped to a file printed nothing until it ended.
    done, _ = trained
    lines = [line for line in done.stderr.splitlines() if line.startswith("training: ")]
    counts = [int(re.match(r"training: ([\d,]+)/400 episodes", line).group(1).replace(",", "")) for line in lines]
    assert len(lines) >= 3 and counts == sorted(counts) and counts[-1] == 400
    assert all(re.search(r", mean return -?[\d,]+\.\d \(last 100 episodes, all lanes\), [\d.]+ s$", line)
               for line in lines[1:]), lines
    assert "\x1b[" not in done.stderr  # no progress bar's escape codes


@pytest.mark.slow  # the module's one training, in a subprocess
def test_qlearn_runs_at_80_columns_keeps_every_folder_whole_with_its_date_and_settings(trained):
    # The issue: every folder was cut to "runs/Taxi..." while the numbers kept spare width.
    _, cwd = trained
    done = qlearn("runs", cwd=cwd)
    assert done.returncode == 0, done.stderr
    [folder] = (cwd / "runs").iterdir()
    created = json.loads((folder / "run.json").read_text())["created"]
    lines = done.stdout.splitlines()
    assert str(Path("runs") / folder.name) in lines  # the whole folder, on a line of its own
    assert any(line.strip().startswith(created[:16].replace("T", " ")) for line in lines)
    assert "      q-learning alpha 0.1 gamma 0.9 epsilon 0.1" in lines
    assert all(len(line) <= WIDTH for line in lines if not line.startswith("runs/"))


def rendered(renderable, width: int = WIDTH) -> list[str]:
    console = Console(width=width, record=True, file=open(os.devnull, "w"))
    console.print(renderable)
    return [line.rstrip() for line in console.export_text().splitlines()]


SUMMARY = {"algo": "expected-sarsa", "eval": {
    "episodes": 1000, "per_seed_mean_return": [7.9] * 4, "mean_return": 7.91, "success_rate": 1.0,
    "mean_length": 13.1, "exact_mean_return": 7.93, "reward_threshold": 8.0,
    "random": {"exact": True, "mean_return": -771.09, "success_rate": 0.028, "mean_length": 198.2},
    "optimal": {"mean_return": 7.93, "success_rate": 1.0, "mean_length": 13.0, "horizon_optimum": 7.93}}}
LABELS = ("random policy (exact)", "trained expected-sarsa", "trained, exact expected return",
          "optimum (value iteration)", "best within the time limit", "Gymnasium reward_threshold")


def test_the_results_table_labels_fit_80_columns_whole():
    # The issue: row labels wrapped mid-phrase at 80 columns.
    lines = rendered(results_table(SUMMARY, "Taxi-v4"))
    assert lines[0] == "Taxi-v4: random vs trained vs optimum"
    for label in LABELS:
        assert any(label in line for line in lines), label
    assert all(len(line) <= WIDTH for line in lines)
    text = " ".join(line.strip() for line in lines)
    assert "1,000 episodes x 4 seeds" in text and "above the true optimum: unreachable" in text


def test_the_title_names_only_the_rows_shown():
    # The issue: "random vs trained vs optimum" over a host env (CartPole) that has no optimum.
    summary = {**SUMMARY, "eval": {**SUMMARY["eval"], "optimal": None, "exact_mean_return": None}}
    lines = rendered(results_table(summary, "CartPole-v1"))
    assert lines[0] == "CartPole-v1: random vs trained"
    assert not any("optimum" in line for line in lines)


def test_try_next_keeps_each_command_and_phrase_whole_at_80_columns():
    run_dir = "runs/quickstart-Taxi-v4-q-learning-20261219-235612"
    suggestions = [(f"qlearn watch {run_dir}", "play the learned policy"),
                   ("qlearn train Taxi-v4 --algo sarsa --seeds 8", "another rule, more seeds"),
                   ("qlearn train FrozenLake-v1 --episodes 20000 --gamma 0.99", "a slippery lake")]
    lines = try_next(suggestions, WIDTH).splitlines()
    assert all(len(line) <= WIDTH for line in lines)
    for command, what in suggestions:
        assert any(line.strip().startswith(command) for line in lines) and any(line.strip().endswith(what)
                                                                            for line in lines)
    assert lines[2:4] == [f"  qlearn watch {run_dir}", "      play the learned policy"]
    assert try_next(suggestions, 200).count("\n") == 1 + len(suggestions)  # wide: one line each


def test_the_listing_puts_the_settings_on_their_own_line_only_when_narrow():
    row = {"run_dir": "runs/x", "created": "2026-12-19T23:56:12", "env": "Taxi-v4", "seeds": 4, "episodes": 10_000,
           "status": "finished", "mean_return": 7.91, "settings": "q-learning alpha 0.1 gamma 0.9 epsilon 0.1"}
    narrow, wide = runs_listing([row], Path("runs"), 80), runs_listing([row], Path("runs"), 200)
    assert narrow.count("\n") == wide.count("\n") + 1  # the run's settings moved down a line
    assert wide.splitlines()[3].startswith("  2026-12-19 23:56  Taxi-v4      4    10,000  finished         7.91  q-l")

