"""`qlearn eval`, `optimal`, `runs` and `watch`: look at what a run (or value iteration) found.

The commands are plain functions; `qlearn.cli.commands` registers them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

import qlearn.cli._api as _api
from qlearn.cli.common import JSON_HELP, console, emit_json, errors, fmt, friendly
from qlearn.cli.env_args import parse_env_args
from qlearn.cli.timing import stamp, timed, timing_lines
from qlearn.errors import QlearnError

RUN_HELP = "A run folder written by `qlearn train`."
BEST_IN_TIME_LIMIT = "best within the time limit"


def results_table(summary: dict[str, Any], subject: str) -> Table:
    """Random baseline vs trained agent (vs the optimum, where one is known), in one table titled
    `subject` and the rows it shows ("Taxi-v4: random vs trained vs optimum")."""
    evaluation = summary["eval"]
    optimum = evaluation.get("optimal") or {}
    random_ = evaluation.get("random") or {}
    shown = ["random", "trained"] + (["optimum"] if optimum else [])
    seeds = len(evaluation.get("per_seed_mean_return") or [])
    notes = [f"Trained: its greedy policy, {evaluation['episodes']:,} episodes x {seeds} seeds."]
    table = Table(title=f"{subject}: {' vs '.join(shown)}", title_justify="left", caption_justify="left")
    for column in ("", "mean return", "success rate", "mean length"):
        table.add_column(column, justify="right" if column else "left")
    # Row labels stay short (at most 33 characters), so that at 80 columns they never wrap.
    kind = "exact" if random_.get("exact") else "simulated"
    table.add_row(f"random policy ({kind})", fmt(random_.get("mean_return")),
                  fmt(random_.get("success_rate"), 3), fmt(random_.get("mean_length"), 1))
    table.add_row(f"trained {summary['algo']}", fmt(evaluation.get("mean_return")),
                  fmt(evaluation.get("success_rate"), 3), fmt(evaluation.get("mean_length"), 1))
    if evaluation.get("exact_mean_return") is not None:
        table.add_row("trained, exact expected return", fmt(evaluation["exact_mean_return"]), "", "")
    if optimum:
        table.add_row("optimum (value iteration)", fmt(optimum["mean_return"]),
                      fmt(optimum.get("success_rate"), 3), fmt(optimum.get("mean_length"), 1))
        table.add_row(BEST_IN_TIME_LIMIT, fmt(optimum["horizon_optimum"]), "", "")
    threshold = evaluation.get("reward_threshold")
    if threshold is not None:
        if optimum and threshold > optimum["horizon_optimum"] + 1e-9:
            notes.append("Gymnasium's reward_threshold is above the true optimum: unreachable.")
        table.add_row("Gymnasium reward_threshold", fmt(float(threshold)), "", "")
    table.caption = " ".join(notes)
    return table


def print_timing(summary: dict[str, Any]) -> None:
    """The timing lines of a training, the numbers `--profile` shows (`qlearn.cli.timing`)."""
    console.print(timing_lines(summary), highlight=False)


@friendly
@timed
def eval_command(
    run: Path = typer.Argument(..., help=RUN_HELP),
    episodes: Optional[int] = typer.Option(None, help="Greedy evaluation episodes per seed (default: 1,000; "
                                                     "100 on a Gymnasium env stepped on the host)."),
    seed: int = typer.Option(1, help="Random seed of the evaluation episodes."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Evaluate a saved run's greedy policy again, per seed and overall."""
    if episodes is not None and episodes < 1:
        raise QlearnError(f"--episodes must be at least 1, got {episodes}.")
    _api.read_record(run)  # a missing or foreign folder is refused before JAX starts
    runs = _api.runs()
    loaded = runs.load(run)
    with _api.phase("evaluate"):
        evaluation = runs.evaluate_run(loaded, episodes=episodes, seed=seed)
    summary = stamp({"run_dir": str(run), "env": loaded.config.env, "algo": loaded.config.algo, "eval": evaluation,
                     "optimal": evaluation["optimal"], "random": evaluation["random"]})
    if as_json:
        return emit_json(summary)
    console.print(results_table(summary, f"{loaded.config.env} ({run})"))


@friendly
@timed
def optimal_command(
    env: str = typer.Argument(..., help="A tabular environment id, e.g. Taxi-v4 or FrozenLake8x8-v1."),
    gamma: float = typer.Option(0.99, help="Discount for value iteration, in (0, 1]."),
    env_arg: list[str] = typer.Option([], "--env-arg", help="The env's own option as KEY=VALUE (repeatable)."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """The true optimum of a tabular env by value iteration, and the random policy beside it."""
    _api.check_env_id(env)
    solution = _api.solve_optimal(env, gamma, **parse_env_args(env, env_arg))
    data = solution.to_dict()
    data["env"] = env
    stamp(data)
    if as_json:
        return emit_json(data)
    table = Table(title=f"{env}: value iteration at gamma {gamma}", title_justify="left")
    table.add_column("policy")
    for column in ("mean return", "mean length", "success rate"):
        table.add_column(column, justify="right")
    table.add_row("greedy optimal", fmt(data["mean_return"], 3), fmt(data["mean_length"], 2), fmt(data["success_rate"], 3))
    table.add_row(BEST_IN_TIME_LIMIT, fmt(data["horizon_optimum"], 3), "", "")
    table.add_row("uniformly random", fmt(data["random_return"], 3), fmt(data["random_length"], 2),
                  fmt(data["random_success_rate"], 3))
    console.print(table)
    limit = data.get("max_steps")
    console.print(f"Exact expected values from the reset distribution, {'no time limit' if limit is None else f'time limit {limit} steps'}.")


@friendly
def runs_command(
    root: Path = typer.Option(Path("runs"), help="Folder holding run folders."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """List the saved runs, newest first (a damaged run folder is named on stderr, the rest listed)."""
    listing = _api.list_runs(root)
    for problem in listing.broken:
        errors.print(problem, highlight=False, soft_wrap=True, markup=False)
    rows = listing.rows
    if as_json:
        return emit_json([{k: v for k, v in row.items() if k != "modified"} for row in rows])
    if not rows:
        console.print(f"No runs under {root}/ yet; try `qlearn quickstart`.")
        return
    console.print(runs_listing(rows, root, console.width), highlight=False, markup=False, soft_wrap=True)


# The columns of a run's line under its folder in `qlearn runs`; the numbers right-aligned, the
# settings last, so that on a narrow terminal they can take a line of their own.
LISTING_COLUMNS = ("date", "env", "seeds", "episodes", "status", "mean return", "settings")
RIGHT_ALIGNED = ("seeds", "episodes", "mean return")


def runs_listing(rows: list[dict[str, Any]], root: Path, width: int) -> str:
    """Every run as its folder on a line of its own (never cut: it is what one copies), then its
    date, env, budget, status, mean return and settings in aligned columns below it; a line
    wider than `width` (the terminal's) puts the settings on one more line, indented."""
    cells = [{"date": (row["created"] or "-")[:16].replace("T", " "), "env": str(row["env"]),
              "seeds": fmt(row["seeds"]), "episodes": fmt_count(row["episodes"]), "status": str(row["status"]),
              "mean return": fmt(row["mean_return"]), "settings": str(row["settings"])} for row in rows]
    widths = {name: max(len(name), *(len(cell[name]) for cell in cells)) for name in LISTING_COLUMNS[:-1]}

    def aligned(values: dict[str, str], name: str) -> str:
        return values[name].rjust(widths[name]) if name in RIGHT_ALIGNED else values[name].ljust(widths[name])

    def line(values: dict[str, str]) -> str:
        columns = "  ".join(aligned(values, name) for name in LISTING_COLUMNS[:-1])
        whole = f"  {columns}  {values['settings']}"
        return whole if len(whole) <= width else f"  {columns.rstrip()}\n      {values['settings']}"

    lines = [f"Runs under {root}/, newest first:", line({name: name for name in LISTING_COLUMNS})]
    for row, cell in zip(rows, cells):
        lines += [row["run_dir"], line(cell)]
    return "\n".join(lines)


def fmt_count(value) -> str:
    """10000 -> "10,000"; `-` when missing."""
    return "-" if value is None else f"{value:,}"


@friendly
def watch_command(
    run: Path = typer.Argument(..., help=RUN_HELP),
    episodes: int = typer.Option(1, help="Episodes to play."),
    lane: int = typer.Option(0, help="Which seed (lane) of the run plays."),
    seed: int = typer.Option(0, help="Random seed of the episodes."),
    delay: float = typer.Option(0.3, help="Seconds between frames in the terminal."),
    max_steps: Optional[int] = typer.Option(None, help="Stop an episode after this many steps (default: the "
                                                       "env's time limit)."),
    gif: Optional[Path] = typer.Option(None, help="Write the episodes as an animated GIF here instead."),
    mp4: Optional[Path] = typer.Option(None, help="Write the episodes as an MP4 video here instead "
                                                  "(pip install 'qlearn\\[video]')."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Play the learned greedy policy on Gymnasium's own env, step by step (or record it)."""
    _api.read_record(run)  # a missing or foreign folder is refused before JAX starts
    quiet = as_json or gif is not None or mp4 is not None
    summary = _api.play(run, episodes=episodes, lane=lane, seed=seed, delay=0.0 if quiet else delay,
                        max_steps=max_steps, gif=gif, mp4=mp4, show=None if as_json else console.print)
    if as_json:
        emit_json(summary)
