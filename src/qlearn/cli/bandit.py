"""`qlearn bandit ...`: simulate bandit strategies for ad selection (a Typer sub-app).

    qlearn bandit simulate --arms 0.10,0.11,0.12,0.09,0.105 --strategies thompson,ucb1,epsilon-greedy \\
        --horizon 100000 --runs 1000 [--seed S] [--plot FILE] [--json]
    qlearn bandit simulate --testbed sutton-barto --strategies epsilon-greedy:0.1,ucb:2,greedy

The A/B test and offline commands (`qlearn.cli.abtest`) are added to `bandit_app` below.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Optional

import typer
from rich import box
from rich.table import Table

from qlearn.cli.abtest import abtest_app, offline_command
from qlearn.cli.common import APP_SETTINGS, JSON_HELP, console, emit_json, errors, friendly
from qlearn.cli.timing import stamp, timed
from qlearn.errors import QlearnError

bandit_app = typer.Typer(**APP_SETTINGS, help="Bandits for ad selection: simulate strategies against the best "
                                               "arm and the Lai-Robbins bound.")
TESTBEDS = ("sutton-barto",)
DEFAULT_ARMS = "0.10,0.11,0.12,0.09,0.105"  # five ads a few tenths of a point apart: a close race


def check_numbers(horizon: int, runs: int) -> None:
    """One sentence for a horizon or a run count out of range, before any other check."""
    from qlearn.limits import check_count

    check_count(horizon, "--horizon (steps per run)", hint="e.g. --horizon 10000")
    check_count(runs, "--runs", hint="e.g. --runs 1000")


def simulate_strategies(bandit, chosen: dict[str, Any], horizon: int, runs: int, key, quiet: bool = False) -> dict:
    """{spec: SimResult} of every strategy on `bandit`, all on the same `key`.

    Common random numbers: run r of every strategy faces the same drawn arms (a testbed's means)
    and the same reward noise at each step, so the strategies in one table differ only by what
    they choose (the strategies draw their own randomness from keys apart from these).
    """
    from qlearn.bandits import simulate
    from qlearn.timings import phase

    results = {}
    for spec, strategy in chosen.items():
        if not quiet:
            errors.print(f"simulating {spec} ({runs:,} runs x {horizon:,} steps)...", highlight=False)
        with phase("train"):  # the simulation, its compiling apart
            results[spec] = simulate.run(bandit, strategy, horizon, runs, key)
    return results


def parse_rates(text: str) -> list[float]:
    """"0.1,0.12" -> [0.1, 0.12], or one sentence saying what is wrong."""
    from qlearn.bandits.arms import check_rates

    try:
        rates = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"--arms {text!r} is not a comma-separated list of click rates such as 0.10,0.12.") from None
    return list(check_rates(rates))


def parse_strategies(text: str, gaussian: bool) -> dict[str, Any]:
    """{spec as written: Strategy}; on Gaussian arms plain "thompson" means the Gaussian posterior."""
    from qlearn.bandits import strategies

    specs = [part.strip() for part in text.split(",") if part.strip()]
    if not specs:
        raise QlearnError(f"--strategies is empty; known strategies are {strategies.known()}.")
    parsed = {}
    for spec in specs:
        strategy = strategies.parse(spec)
        if gaussian and spec.lower() in ("thompson", "ts", "thompson-sampling"):
            strategy = strategies.thompson_gaussian()
        elif gaussian and strategy.bernoulli_only:
            raise QlearnError(f"strategy {spec} needs click rates in [0, 1] and cannot run on the Gaussian testbed; "
                              f"try thompson, ucb1 or epsilon-greedy.")
        parsed[spec] = strategy
    return parsed


def regret_plot(results: dict, bound_curve, path: Path, title: str) -> None:
    """Mean cumulative regret of each strategy against steps, with the Lai-Robbins bound dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    figure, axes = plt.subplots(figsize=(8, 5))
    for spec, result in results.items():
        curve = result.regret_curve
        steps = np.unique(np.linspace(1, len(curve), min(len(curve), 2000)).astype(int))
        axes.plot(steps, curve[steps - 1], label=spec)
    if bound_curve is not None:
        steps, values = bound_curve
        axes.plot(steps, values, "k--", label="Lai-Robbins bound")
    axes.set_xlabel("step (impressions)")
    axes.set_ylabel("mean cumulative pseudo-regret")
    axes.set_title(title)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


@bandit_app.command("simulate")
@friendly
@timed
def simulate_command(
    arms: Optional[str] = typer.Option(None, help="Bernoulli click rates, comma-separated, e.g. 0.10,0.11,0.12."),
    testbed: Optional[str] = typer.Option(None, help="sutton-barto: a fresh 10-armed Gaussian testbed every run."),
    strategies_text: str = typer.Option("thompson,ucb1,epsilon-greedy", "--strategies",
                                        help="Comma-separated name[:param], e.g. epsilon-greedy:0.1,ucb:2,softmax:0.2."),
    horizon: int = typer.Option(10_000, help="Steps (impressions) per run."),
    runs: int = typer.Option(1000, help="Independent runs, simulated side by side."),
    seed: int = typer.Option(0, help="Root random seed."),
    plot: Optional[Path] = typer.Option(None, help="Save a regret plot (PNG) with the Lai-Robbins bound here."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    against: Optional[str] = typer.Option(None, help="Drive a running `qlearn serve` at this URL with the arms "
                                                     "(key in $QLEARN_SERVE_KEY) and print its regret beside "
                                                     "the in-process simulation."),
):
    """Simulate bandit strategies and report regret against the best arm and the Lai-Robbins bound."""
    check_numbers(horizon, runs)  # before anything else, each with its own sentence
    if against is not None:
        from qlearn.cli.serve import rehearse_command

        return rehearse_command(against, arms, strategies_text, horizon, runs, seed, as_json)
    if arms is not None and testbed is not None:
        raise QlearnError("give either --arms or --testbed, not both (e.g. --arms 0.10,0.12 or --testbed sutton-barto).")
    if testbed is not None and testbed.lower() not in TESTBEDS:
        raise QlearnError(f"unknown testbed {testbed!r}; the known testbed is sutton-barto.")
    default_problem = arms is None and testbed is None
    if default_problem:
        arms = DEFAULT_ARMS
        if not as_json:
            console.print(f"No --arms or --testbed given: five ads with click rates {DEFAULT_ARMS} "
                          "(give --arms or --testbed sutton-barto for another problem).", highlight=False)
    from qlearn.timings import phase

    with phase("import"):
        import jax
        import numpy as np

        from qlearn.bandits import arms as arms_lib
        from qlearn.bandits import regret

    started = time.perf_counter()
    bandit = arms_lib.bernoulli(parse_rates(arms)) if arms is not None else arms_lib.sutton_barto(10)
    chosen = parse_strategies(strategies_text, gaussian=bandit.kind == "gaussian")
    results = simulate_strategies(bandit, chosen, horizon, runs, jax.random.key(seed), quiet=as_json)
    from qlearn.bandits.simulate import regret_ci

    bound = regret.bandit_bound(bandit, horizon)
    summary = {
        "horizon": horizon, "runs": runs, "bandit": bandit.name, "seed": seed, "default_problem": default_problem,
        "arms": None if bandit.fixed_means is None else [float(m) for m in bandit.fixed_means],
        "lai_robbins_bound": bound, "wall_seconds": time.perf_counter() - started,
        "strategies": {spec: {
            "regret": float(result.pseudo_regret.mean()),
            "regret_ci": list(regret_ci(result.pseudo_regret)),
            "mean_reward": result.mean_reward,
            "mean_reward_last100": result.mean_reward_last100,
            "optimal_action_rate_last100": result.optimal_action_rate_last100,
            "clicks_lost": float(result.clicks_lost.mean()),
            "chose_best_rate": float(result.chose_best.mean()),
            "decisions_per_second": result.decisions_per_second,
        } for spec, result in results.items()},
    }
    if plot is not None:
        curve = None
        if bound is not None:
            steps = np.unique(np.linspace(1, horizon, min(horizon, 2000)).astype(int))
            curve = (steps, regret.lai_robbins_curve(bandit.fixed_means, steps, bandit.kind, bandit.std))
        regret_plot(results, curve, plot, f"{bandit.name}: {runs:,} runs")
        summary["plot"] = str(plot)
    summary["wall_seconds"] = time.perf_counter() - started
    stamp(summary)
    if as_json:
        return emit_json(summary)
    # Eight columns one space apart, no rules but the header's: the sheet fits 80 columns with a
    # strategy as long as "epsilon-greedy" and regrets in the thousands, nothing cut to an ellipsis
    # (headers wrap onto up to three lines, each word at most seven letters).
    table = Table(title=f"{bandit.name}: {runs:,} runs x {horizon:,} steps", title_justify="left",
                  box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, padding=(0, 0))
    lost = "clicks lost" if bandit.kind == "bernoulli" else "reward lost"
    table.add_column("strategy", no_wrap=True)
    for column in ("regret", "95% CI", lost, "mean reward", "last 100 reward", "last 100 optimal",
                   "most pulled is best"):
        table.add_column(column, justify="right", no_wrap=column == "95% CI")
    for spec, row in summary["strategies"].items():
        low, high = row["regret_ci"]
        table.add_row(spec, f"{row['regret']:,.1f}", f"{low:,.1f}-{high:,.1f}", f"{row['clicks_lost']:,.1f}",
                      f"{row['mean_reward']:.4f}", f"{row['mean_reward_last100']:.4f}",
                      f"{row['optimal_action_rate_last100']:.1%}", f"{row['chose_best_rate']:.1%}")
    console.print(table)
    if bound is not None:
        console.print(f"Lai-Robbins asymptotic lower bound at {horizon:,} steps: {bound:,.1f} "
                      f"(asymptotic: good strategies can end below it at a finite horizon).")
    else:
        console.print("The Lai-Robbins bound does not apply here (the testbed draws new arms every run).")
    if plot is not None:
        console.print(f"Regret plot saved to [bold]{plot}[/]")
    console.print(f"{summary['timings']['total']:.1f} s in all.", highlight=False)


# -- A/B tests and offline evaluation ----------------------------------------------------------
bandit_app.add_typer(abtest_app, name="abtest", help="Plan and analyse A/B/n tests, and run them beside bandits.")
bandit_app.command("offline")(offline_command)
