"""`qlearn eval`, `optimal`, `runs` and `watch`: look at what a run (or value iteration) found.

The commands are plain functions; `qlearn.cli.app` registers them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

import qlearn.cli._api as _api
from qlearn.cli.common import JSON_HELP, console, emit_json, errors, fmt, friendly
from qlearn.cli.env_args import parse_env_args
from qlearn.cli.timing import stamp, timed
from qlearn.errors import QlearnError

RUN_HELP = "A run folder written by `qlearn train`."


def results_table(summary: dict[str, Any], title: str) -> Table:
    """Random baseline vs trained agent vs optimum, in one table."""
    evaluation = summary["eval"]
    optimum = evaluation.get("optimal") or {}
    random_ = evaluation.get("random") or {}
    table = Table(title=title, title_justify="left")
    for column in ("", "mean return", "success rate", "mean length"):
        table.add_column(column, justify="right" if column else "left")
    kind = "exact" if random_.get("exact") else "simulated"
    table.add_row(f"random policy ({kind})", fmt(random_.get("mean_return")),
                  fmt(random_.get("success_rate"), 3), fmt(random_.get("mean_length"), 1))
    table.add_row(f"trained {summary['algo']} (greedy, {evaluation['episodes']} episodes x "
                  f"{len(evaluation.get('per_seed_mean_return') or [])} seeds)",
                  fmt(evaluation.get("mean_return")), fmt(evaluation.get("success_rate"), 3),
                  fmt(evaluation.get("mean_length"), 1))
    if evaluation.get("exact_mean_return") is not None:
        table.add_row("trained, exact expected return", fmt(evaluation["exact_mean_return"]), "", "")
    if optimum:
        table.add_row("optimum (value iteration)", fmt(optimum["mean_return"]),
                      fmt(optimum.get("success_rate"), 3), fmt(optimum.get("mean_length"), 1))
        table.add_row("best possible within the time limit", fmt(optimum["horizon_optimum"]), "", "")
    threshold = evaluation.get("reward_threshold")
    if threshold is not None:
        note = ""
        if optimum and threshold > optimum["horizon_optimum"] + 1e-9:
            note = " (above the true optimum: unreachable)"
        table.add_row(f"Gymnasium reward_threshold{note}", fmt(float(threshold)), "", "")
    return table


def print_timing(summary: dict[str, Any]) -> None:
    console.print(f"{summary['env_steps']:,} env steps in {summary['train_seconds']:.2f} s "
                  f"({summary['steps_per_second']:,.0f} steps/s) after {summary['compile_seconds']:.2f} s compiling; "
                  f"{summary['wall_seconds']:.1f} s in all.")


@friendly
@timed
def eval_command(
    run: Path = typer.Argument(..., help=RUN_HELP),
    episodes: int = typer.Option(1000, help="Greedy evaluation episodes per seed."),
    seed: int = typer.Option(1, help="Random seed of the evaluation episodes."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Evaluate a saved run's greedy policy again, per seed and overall."""
    if episodes < 1:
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
    console.print(results_table(summary, f"{loaded.config.env}: {run}"))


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
    table.add_row("best possible within the time limit", fmt(data["horizon_optimum"], 3), "", "")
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
    table = Table(title=f"Runs under {root}/", title_justify="left")
    for column in ("run", "env", "algo", "seeds", "episodes", "status", "mean return"):
        table.add_column(column)
    for row in rows:
        table.add_row(row["run_dir"], str(row["env"]), str(row["algo"]), str(row["seeds"]), str(row["episodes"]),
                      str(row["status"]), fmt(row["mean_return"]))
    console.print(table)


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
