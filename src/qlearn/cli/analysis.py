"""`qlearn compare`, `qlearn plot` and `qlearn report`: the analysis commands (`qlearn.cli.commands`
registers them)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from qlearn.cli.common import JSON_HELP, console, emit_json, fmt, friendly
from qlearn.cli.timing import stamp, timed
from qlearn.timings import phase
from qlearn.errors import QlearnError

COMPARE_HELP = """Compare runs with sound statistics over their seeds.

The unit of statistics is the seed: each seed's greedy evaluation after training (the exact
expected return where the env has a transition table) is one sample. The table gives each run's
interquartile mean (IQM) with a 95% stratified-bootstrap interval, its mean, the fraction of seeds
that solved the env, and the distance to the optimum; below it, P(row > column), the chance that
a seed of one run beats a seed of the other. A winner is named only if the run with the best IQM
has the 95% interval of P(best > other) above 0.5 against every other run.
"""


def comparison_table(comparison) -> Table:
    """The rich table of a `Comparison`: one row per run."""
    scale = " (normalised)" if comparison.normalised else ""
    table = Table(title=f"{comparison.metric}{scale} per seed after training: IQM with 95% CI", title_justify="left")
    for column in ("run", "env", "algo", "seeds", "IQM [95% CI]", "mean", "solved", "to optimum"):
        table.add_column(column, justify="left" if column in ("run", "env", "algo") else "right")
    for entry in comparison.entries:
        solved = "-" if entry.solved_fraction is None else f"{entry.solved_fraction:.0%}"
        table.add_row(entry.label, entry.env_id, entry.algo, str(entry.scores.size),
                      f"{fmt(entry.iqm.value)} [{fmt(entry.iqm.low)}, {fmt(entry.iqm.high)}]",
                      fmt(float(entry.scores.mean())), solved, fmt(entry.distance_to_optimum))
    return table


def improvement_table(comparison) -> Table:
    """P(row > column) with its 95% interval for every pair."""
    labels = [entry.label for entry in comparison.entries]
    table = Table(title="P(row beats column), 95% CI", title_justify="left")
    table.add_column("")
    for index in range(len(labels)):
        table.add_column(f"#{index + 1}", justify="right")
    for row_index, x in enumerate(labels):
        cells = []
        for y in labels:
            estimate = comparison.improvement.get((x, y))
            cells.append("" if estimate is None else f"{estimate.value:.2f} [{estimate.low:.2f}, {estimate.high:.2f}]")
        table.add_row(f"#{row_index + 1} {x}", *cells)
    return table


@friendly
@timed
def compare_command(
    runs: list[Path] = typer.Argument(..., help="Run folders written by `qlearn train`."),
    metric: str = typer.Option("return", help="return, success or length (shorter is better)."),
    normalise: bool = typer.Option(False, "--normalise", help="Compare scores normalised between the random "
                                                              "policy (0) and the optimum (1); needed for runs of different envs."),
    reps: int = typer.Option(2000, help="Bootstrap resamples."),
    seed: int = typer.Option(0, help="Seed of the bootstrap resamples."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    if reps < 100:
        raise QlearnError(f"--reps must be at least 100 for a 95% interval, got {reps}.")
    with phase("import"):
        from qlearn.analysis.compare import compare
    with phase("evaluate"):
        comparison = compare(runs, metric=metric, normalise=normalise, reps=reps, seed=seed)
    timings = stamp({})["timings"]
    if as_json:
        return emit_json({**comparison.to_json(), "timings": timings})
    console.print(comparison_table(comparison))
    if len(comparison.entries) > 1:
        console.print(improvement_table(comparison))
    if comparison.winner is None:
        console.print(f"No winner: {comparison.reason}.")
    else:
        console.print(f"Winner: [bold]{comparison.winner}[/] ({comparison.reason}).")


@friendly
def plot_command(
    runs: list[Path] = typer.Argument(..., help="Run folders written by `qlearn train`."),
    kind: str = typer.Option("curve", help="curve, qvalues, policy, schedule, cliff-paths or profile."),
    out: Path = typer.Option(..., "-o", "--out", help="The image to write: .png or .svg."),
    window: int = typer.Option(100, help="Episodes in the rolling window of a learning curve."),
    lane: int = typer.Option(0, help="Which seed (lane) to draw for qvalues, policy and cliff-paths."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Draw runs: learning curves, Q-values and policy on the grid, schedules, cliff paths, profiles."""
    from qlearn.analysis import plots

    written = plots.plot_runs(runs, kind=kind, out=out, window=window, lane=lane)
    if as_json:
        return emit_json({"kind": kind, "out": str(written), "bytes": written.stat().st_size,
                          "runs": [str(r) for r in runs]})
    console.print(f"Wrote {written}")


@friendly
@timed
def report_command(
    runs: list[Path] = typer.Argument(..., help="Run folders written by `qlearn train`."),
    out: Path = typer.Option(Path("report.html"), "-o", "--out", help="The HTML page to write."),
    metric: str = typer.Option("return", help="The metric of the comparison table."),
    normalise: bool = typer.Option(False, "--normalise", help="Normalise scores (needed for different envs)."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Write one self-contained HTML page: configs, the comparison, the plots, optimum and baseline."""
    with phase("import"):
        from qlearn.analysis.report import write_report
    with phase("save"):  # the comparison and the plots are computed as the page is written
        written = write_report(runs, out, metric=metric, normalise=normalise)
    summary = stamp({"out": str(written), "bytes": written.stat().st_size, "runs": [str(r) for r in runs]})
    if as_json:
        return emit_json(summary)
    console.print(f"Wrote {written} (open it in any browser; it needs no server).")
