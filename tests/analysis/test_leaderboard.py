"""`qlearn leaderboard`: episodes to solve and best 100-episode means against hand-computed metrics, on
run folders made by real tiny runs and planted ones with hand-written returns; damaged folders
named and skipped; the terminal, Markdown, JSON and HTML outputs (the page in headless Chromium)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from qlearn.analysis import leaderboard as lb
from qlearn.analysis import leaderboard_pages as pages
from qlearn.cli import app
from qlearn.errors import QlearnError

TAXI_THRESHOLD = 8.0  # Taxi-v4's reward_threshold


@pytest.fixture(scope="module")
def root(trained, tmp_path_factory) -> Path:
    """Run folders: a real tiny Taxi run (the analysis tests' own, 4 seeds x 200 episodes), a planted
    copy of it with hand-written returns and greedy results, and damaged copies."""
    root = tmp_path_factory.mktemp("leaderboard-runs")
    shutil.copytree(trained("taxi_200"), root / "taxi")
    plant(root / "taxi", root / "taxi-planted")
    for name in ("bad-json", "no-metrics", "running", "bad-summary"):
        shutil.copytree(root / "taxi", root / name)
    (root / "bad-json" / "run.json").write_text("{not json")
    (root / "no-metrics" / "metrics.csv").unlink()
    record = json.loads((root / "running" / "run.json").read_text())
    (root / "running" / "run.json").write_text(json.dumps({**record, "status": "running"}))
    (root / "bad-summary" / "summary.json").write_text("[1, 2")
    return root


def plant(source: Path, target: Path) -> None:
    """A copy of `source` (4 seeds x 200 episodes) whose seeds 0-2 return 0 for 100 episodes and then
    10 (the last-100 mean first reaches 8 at episode 180; best 10), whose seed 3 returns 5 throughout
    (never solved; best 5), and whose greedy exact returns are 1, 3, 1, 3; a GIF beside it."""
    shutil.copytree(source, target)
    frame = pd.read_csv(target / "metrics.csv")
    episode = frame["episode"] - frame.groupby("seed")["episode"].transform("min")  # 0..199 per seed
    frame["return"] = np.where(frame["seed"] < 3, np.where(episode < 100, 0.0, 10.0), 5.0)
    frame.to_csv(target / "metrics.csv", index=False)
    summary = json.loads((target / "summary.json").read_text())
    summary["eval"]["per_seed_exact_mean_return"] = [1.0, 3.0, 1.0, 3.0]
    (target / "summary.json").write_text(json.dumps(summary))
    (target / "landing.gif").write_bytes(b"GIF89a")


@pytest.fixture(scope="module")
def board(root) -> lb.Leaderboard:
    return lb.leaderboard(runs=root)


def entry_of(board: lb.Leaderboard, name: str) -> lb.Entry:
    return next(entry for entry in board.rows if Path(entry.run_dir).name == name)


# -- the numbers, by hand --------------------------------------------------------------------------
def test_solved_at_is_the_episode_that_completes_the_first_window_at_the_threshold():
    assert lb.solved_at(np.full(100, 8.0), 8.0) == 100  # reaching the threshold counts
    assert lb.solved_at(np.full(99, 500.0), 8.0) is None  # no full window yet
    assert lb.solved_at(np.r_[np.zeros(100), np.full(100, 10.0)], 8.0) == 180  # mean 10 (E - 100) / 100
    assert lb.solved_at(np.full(300, 7.99), 8.0) is None
    assert lb.best_window_mean(np.r_[np.zeros(100), np.full(50, 4.0), np.zeros(60)]) == pytest.approx(2.0)
    assert lb.best_window_mean(np.array([1.0, 2.0, 6.0])) == pytest.approx(3.0)  # fewer than 100: all of them


def test_the_median_episode_counts_an_unsolved_seed_as_never():
    assert lb.median_solved([100, 200]) == 150
    assert lb.median_solved([180, None, 300]) == 300
    assert lb.median_solved([180, None]) is None and lb.median_solved([None, None, 5]) is None


def test_the_planted_run_reads_as_computed_by_hand(board):
    planted = entry_of(board, "taxi-planted")
    assert planted.solved_at == [180, 180, 180, None] and planted.solved_median == 180 and planted.solved_seeds == 3
    # best 100 per seed: 10, 10, 10, 5, mean 8.75. A resample of the 4 seeds holds j fives (j ~ Bin(4, 1/4))
    # and has mean 10 - 1.25 j: P(j = 0) = 0.32 puts the 97.5th percentile at 10, P(j >= 3) = 0.051 and
    # P(j = 4) = 0.004 put the 2.5th at j = 3, 6.25.
    assert planted.best_window.mean == pytest.approx(8.75)
    assert (planted.best_window.low, planted.best_window.high) == pytest.approx((6.25, 10.0))
    # greedy 1, 3, 1, 3: a resample's mean is 1 + k / 2 (k threes ~ Bin(4, 1/2)), P(k = 0) = P(k = 4) = 1/16
    assert planted.greedy.mean == pytest.approx(2.0) and planted.greedy_source == "per_seed_exact_mean_return"
    assert (planted.greedy.low, planted.greedy.high) == pytest.approx((1.0, 3.0))
    assert planted.gif.endswith("landing.gif") and planted.settings == "episodes=200"


def test_a_real_run_reads_as_its_own_metrics_say(board, root):
    taxi = entry_of(board, "taxi")
    frame = pd.read_csv(root / "taxi" / "metrics.csv")
    best, solved = [], []
    for _, rows in frame.groupby("seed"):
        returns = rows.sort_values("episode")["return"].to_numpy()
        means = np.convolve(returns, np.ones(100) / 100, "valid")  # means[k]: episodes k+1 .. k+100
        best.append(means.max())
        solved.append(int(np.argmax(means >= TAXI_THRESHOLD)) + 100 if (means >= TAXI_THRESHOLD).any() else None)
    assert taxi.best_window.mean == pytest.approx(np.mean(best)) and taxi.solved_at == solved
    summary = json.loads((root / "taxi" / "summary.json").read_text())
    assert taxi.greedy.mean == pytest.approx(np.mean(summary["eval"]["per_seed_exact_mean_return"]))
    assert taxi.seeds == 4 and taxi.episodes == 200 and taxi.wall_seconds == pytest.approx(summary["wall_seconds"])


def test_boards_are_per_env_sorted_best_first_with_reference_rows(board, root):
    assert [b.env for b in board.boards] == ["Taxi-v4"]
    taxi_board = board.boards[0]
    assert [Path(e.run_dir).name for e in taxi_board.entries] == ["taxi-planted", "taxi"]  # greedy 2.0 first
    names = {r.name: r for r in taxi_board.references}
    summary = json.loads((root / "taxi" / "summary.json").read_text())["eval"]
    assert names["random policy (exact)"].value == pytest.approx(summary["random"]["mean_return"])
    assert names["optimum (value iteration)"].value == pytest.approx(summary["optimal"]["horizon_optimum"])
    assert names["threshold"].value == TAXI_THRESHOLD and "unreachable" in names["threshold"].source


def test_published_figures_are_the_zoos_with_their_source():
    threshold, rows = lb.reference_rows("LunarLander-v3", {"reward_threshold": 200.0,
                                                           "random": {"mean_return": -180.0, "exact": False}})
    assert threshold == 200.0
    assert [(r.name, r.value, r.spread, r.url) for r in rows] == [
        ("random policy (simulated)", -180.0, None, None), ("threshold", 200.0, None, None),
        ("DQN, rl-baselines3-zoo benchmark (100k steps, measured on LunarLander-v2)", 154.382, 79.241, lb.ZOO_URL)]
    assert {env: (p.mean, p.std) for env, p in lb.PUBLISHED.items()} == {
        "LunarLander-v3": (154.382, 79.241), "Acrobot-v1": (-76.639, 11.752), "MountainCar-v0": (-100.849, 9.925),
        "CartPole-v1": (500.0, 0.0)}


def test_damaged_folders_are_named_and_skipped(board, root):
    skipped = "\n".join(board.skipped)
    assert len(board.skipped) == 4, skipped
    assert f"{root / 'bad-json'} is skipped: run.json is not valid JSON" in skipped
    assert re.search(rf"{re.escape(str(root / 'no-metrics'))} is skipped: .*metrics", skipped)
    assert f"{root / 'running'} is skipped: it has not finished (status running)" in skipped
    assert f"{root / 'bad-summary'}" in skipped
    assert {Path(entry.run_dir).name for entry in board.rows} == {"taxi", "taxi-planted"}


def test_envs_filter_and_an_env_with_no_runs(root):
    only = lb.leaderboard(["Taxi-v4", "Acrobot-v1"], runs=root)
    assert [b.env for b in only.boards] == ["Taxi-v4"] and only.missing == ["Acrobot-v1"]
    with pytest.raises(QlearnError, match="is not a folder of runs"):
        lb.leaderboard(runs=root / "nowhere")


def test_the_python_api_is_the_module_function(root):
    import qlearn

    assert qlearn.leaderboard is lb.leaderboard


# -- the outputs -----------------------------------------------------------------------------------
def invoke(*args):
    return CliRunner().invoke(app, ["leaderboard", *map(str, args)], env={"COLUMNS": "80"})


def test_the_terminal_table_fits_80_columns_and_names_the_skipped(root):
    done = invoke("--runs", root)
    assert done.exit_code == 0, done.output
    lines = done.stdout.splitlines()
    folders = {str(root / name) for name in ("taxi", "taxi-planted")}
    # every line fits, but a folder's, which is never cut (it is what one copies)
    assert all(len(line) <= 80 for line in lines if not any(folder in line for folder in folders))
    assert "Taxi-v4: 2 run(s), best first; threshold 8.00" in done.stdout and "180 (3/4)" in done.stdout
    assert "is skipped" in done.stderr and "is skipped" not in done.stdout


def test_taxi_v3_means_the_runs_of_taxi_v4(root):
    done = invoke("Taxi-v3", "--runs", root, "--json")
    assert [b["env"] for b in json.loads(done.stdout)["boards"]] == ["Taxi-v4"]


def test_json_and_markdown(root):
    data = json.loads(invoke("--runs", root, "--json").stdout)
    planted = next(e for b in data["boards"] for e in b["entries"] if e["run_dir"].endswith("taxi-planted"))
    assert planted["solved_at"] == [180, 180, 180, None] and planted["best_window"] == {"mean": 8.75, "ci": [6.25, 10.0]}
    assert data["interval"] == lb.INTERVAL and len(data["skipped"]) == 4
    markdown = invoke("--runs", root, "--markdown").stdout
    assert "## Taxi-v4" in markdown and "| 1 | q-learning | episodes=200 | 180 (3/4) | 8.75 [6.25, 10.00] |" in markdown
    assert "[GIF](" in markdown
    _, references = lb.reference_rows("CartPole-v1", {"reward_threshold": 475.0})
    published = lb.Leaderboard("runs", [lb.Board("CartPole-v1", 475.0, [], references)], [], [])
    assert f"| 500.00 +- 0.00 | [rl-baselines3-zoo benchmark]({lb.ZOO_URL}) |" in pages.to_markdown(published)


def test_flags_that_exclude_each_other_are_one_sentence(root, tmp_path):
    done = invoke("--runs", root, "--json", "--markdown")
    assert done.exit_code == 2 and "Give one of --markdown, --html FILE and --json" in done.output
    done = invoke("--runs", root, "--html", tmp_path / "board.pdf")
    assert done.exit_code == 2 and "is an .html file" in done.output


def test_the_html_page_is_self_contained_and_renders_in_headless_chromium(root, tmp_path):
    import chromium

    out = tmp_path / "board.html"
    assert invoke("--runs", root, "--html", out).exit_code == 0
    page = out.read_text()
    assert "<script" not in page.lower() and not re.search(r"""src\s*=\s*["']?(https?:|//)""", page)
    assert "8.75 [6.25, 10.00]" in page and "Skipped" in page
    executable = chromium.find_chromium()
    if executable is None:
        pytest.skip("chromium is not installed (CI installs it: apt-get install -y chromium)")
    result = chromium.check_page(executable, out, tmp_path / "page.png")
    assert result["errors"] == [] and result["title"] == f"qlearn leaderboard: {root}"
    assert (tmp_path / "page.png").read_bytes().startswith(b"\x89PNG")


def test_the_command_starts_no_jax(root, tmp_path):
    """It reads JSON and CSV only: no JAX, Flax, Optax or matplotlib in a fresh interpreter."""
    import os
    import subprocess
    import sys

    script = ("import json, sys\nsys.argv = ['qlearn', 'leaderboard', '--runs', sys.argv[1], '--json']\n"
              "from qlearn.cli import main\ntry:\n    main()\nexcept SystemExit:\n    pass\n"
              "print(json.dumps(sorted(m for m in ('jax', 'flax', 'optax', 'matplotlib') if m in sys.modules)))\n")
    src = str(Path(__file__).resolve().parents[2] / "src")
    done = subprocess.run([sys.executable, "-c", script, str(root)], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [src, os.environ.get("PYTHONPATH")]))})
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == []
