"""`qlearn bandit abtest plan|analyse|versus` and `qlearn bandit offline`: the A/B test and logged clicks.

`abtest_app` is registered on the bandit command with `bandit_app.add_typer(abtest_app, name="abtest")`
and `offline_command` with `bandit_app.command("offline")(offline_command)`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from qlearn.cli.common import APP_SETTINGS, JSON_HELP, console, emit_json, friendly
from qlearn.cli.timing import stamp, timed
from qlearn.timings import phase
from qlearn.errors import QlearnError

abtest_app = typer.Typer(**APP_SETTINGS, help="Plan and analyse a classic A/B/n test, and run it beside bandit strategies.")

DEFAULT_OFFLINE = "thompson,epsilon-greedy:0.1,linucb:1.0"


# -- parsing --------------------------------------------------------------------------------------
def number_list(text: str, name: str, kind=float) -> list:
    """`0.10,0.11,0.12` as numbers, or one sentence saying what is wrong."""
    parts = [part.strip() for part in str(text).split(",") if part.strip()]
    if not parts:
        raise QlearnError(f"--{name} is empty; give comma-separated numbers such as 0.10,0.11.")
    try:
        values = [kind(part) for part in parts]
    except ValueError:
        raise QlearnError(f"--{name} {text!r} is not a comma-separated list of {'whole ' if kind is int else ''}numbers.") from None
    return values


def _rates(text: str) -> list[float]:
    from qlearn.bandits.abtest import check_rates

    return check_rates(number_list(text, "arms")).tolist()


def _correction(text: str) -> Optional[str]:
    lowered = text.strip().lower()
    if lowered in ("none", "no", "off", ""):
        return None
    if lowered not in ("bonferroni", "sidak"):
        raise QlearnError(f"--correction {text!r} is not one of bonferroni, sidak, none.")
    return lowered


def _strategy_names(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise QlearnError("--strategies is empty; give names such as thompson,epsilon-greedy:0.1.")
    return names


def _ci(ci) -> str:
    return f"[{ci[0]:,.4g}, {ci[1]:,.4g}]"


# -- plan -----------------------------------------------------------------------------------------
@abtest_app.command("plan")
@friendly
def plan_command(
    baseline: float = typer.Option(..., help="The control's click rate, e.g. 0.10."),
    mde: float = typer.Option(..., help="Minimum detectable effect: absolute (0.01 = 10% -> 11%), or relative with --relative."),
    relative: bool = typer.Option(False, "--relative/--absolute", help="Read --mde as a fraction of the baseline."),
    arms: int = typer.Option(2, help="Number of arms (control plus variants); above 2 it is an A/B/n test."),
    alpha: float = typer.Option(0.05, help="Family-wise significance level (two-sided)."),
    power: float = typer.Option(0.8, help="Chance of detecting a true effect of size --mde."),
    correction: str = typer.Option("bonferroni", help="Multiple-comparison correction for A/B/n: bonferroni, sidak or none."),
    variance: str = typer.Option("pooled", help="pooled (Fleiss, the textbook), baseline (Evan Miller) or arcsine (Cohen's h)."),
    daily: Optional[int] = typer.Option(None, help="Impressions per day, to say how many days the test takes."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Sample size per arm of a two-sided two-proportion z-test (A/B or A/B/n)."""
    from qlearn.bandits import abtest

    planned = abtest.plan(baseline, mde, alpha=alpha, power=power, n_arms=arms, relative=relative,
                          correction=_correction(correction), variance=variance)
    data = planned.to_dict()
    if daily is not None:
        if daily < 1:
            raise QlearnError(f"--daily must be at least 1 impression a day, got {daily}.")
        data["days"] = planned.total / daily
    if as_json:
        return emit_json(data)
    table = Table(title=f"A/B{'/n' if arms > 2 else ''} test plan: {baseline:g} -> {planned.target_rate:.4g}",
                  title_justify="left")
    table.add_column("")
    table.add_column("value", justify="right")
    table.add_row("sample size per arm", f"{planned.per_arm:,}")
    table.add_row(f"total impressions ({arms} arms)", f"{planned.total:,}")
    table.add_row("minimum detectable effect (absolute)", f"{planned.min_detectable_effect:.4g}")
    table.add_row("significance (two-sided) / per test", f"{alpha:g} / {planned.per_test_alpha:.4g}")
    table.add_row("power", f"{power:g}")
    if "days" in data:
        table.add_row("days at --daily impressions", f"{data['days']:.1f}")
    console.print(table)
    console.print(f"Two-proportion z-test, {variance} variance"
                  + (f", {planned.correction} correction over {planned.comparisons} comparisons with the control."
                     if planned.correction else "."))


# -- analyse --------------------------------------------------------------------------------------
@abtest_app.command("analyse")
@friendly
def analyse_command(
    clicks: str = typer.Option(..., help="Clicks per arm, control first: 100,130."),
    impressions: str = typer.Option(..., help="Impressions per arm, same order: 1000,1000."),
    names: Optional[str] = typer.Option(None, help="Arm names, comma-separated (default A, B, C, ...)."),
    alpha: float = typer.Option(0.05, help="Family-wise significance level (two-sided)."),
    compare: str = typer.Option("control", help="Test every arm against the 'control' (the first) or the 'best'."),
    correction: str = typer.Option("bonferroni", help="bonferroni, sidak or none (A/B/n)."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Click rates with Wilson intervals, pooled z-tests and the winner (if any)."""
    from qlearn.bandits import abtest

    click_counts = number_list(clicks, "clicks")
    impression_counts = number_list(impressions, "impressions")
    arm_names = [n.strip() for n in names.split(",")] if names else None
    if arm_names is not None and len(arm_names) != len(click_counts):
        raise QlearnError(f"--names gives {len(arm_names)} names for {len(click_counts)} arms.")
    result = abtest.analyse(click_counts, impression_counts, alpha=alpha, compare=compare,
                            correction=_correction(correction), names=arm_names)
    if as_json:
        return emit_json(result)
    confidence = f"{100 * (1 - alpha):g}%"
    arms = Table(title="Click rates", title_justify="left")
    for column in ("arm", "clicks", "impressions", "rate", f"{confidence} Wilson interval"):
        arms.add_column(column, justify="left" if column == "arm" else "right")
    for row in result["arms"]:
        arms.add_row(row["arm"], f"{row['clicks']:,.0f}", f"{row['impressions']:,.0f}", f"{row['rate']:.4%}",
                     f"[{row['ci'][0]:.4%}, {row['ci'][1]:.4%}]")
    console.print(arms)
    tests = Table(title=f"Pooled two-proportion z-tests (per-test alpha {result['per_test_alpha']:.4g})",
                  title_justify="left")
    for column in ("arm", "vs", "difference", f"{confidence} interval", "lift", "z", "p-value", "significant"):
        tests.add_column(column, justify="left" if column in ("arm", "vs") else "right")
    for row in result["comparisons"]:
        lift = "-" if row["relative_lift"] is None else f"{row['relative_lift']:+.1%}"
        tests.add_row(row["arm"], row["versus"], f"{row['difference']:+.4%}",
                      f"[{row['difference_ci'][0]:+.4%}, {row['difference_ci'][1]:+.4%}]", lift, f"{row['z']:.3f}",
                      f"{row['p_value']:.4g}", "yes" if row["significant"] else "no")
    console.print(tests)
    console.print(f"Winner: [bold]{result['winner']}[/]" if result["winner"] else
                  "No significant winner: keep the control or collect more impressions.")


# -- versus ---------------------------------------------------------------------------------------
@abtest_app.command("versus")
@friendly
@timed
def versus_command(
    arms: str = typer.Option("0.10,0.11,0.12,0.09,0.105", help="Click rates of the ads, the control first."),
    horizon: int = typer.Option(100_000, help="Impressions per run."),
    runs: int = typer.Option(200, help="Independent runs (each with its own clicks)."),
    strategies: str = typer.Option("thompson,epsilon-greedy:0.1", help="Bandit strategies beside the A/B test."),
    mde: float = typer.Option(0.10, help="The A/B test's minimum detectable effect (relative unless --absolute)."),
    relative: bool = typer.Option(True, "--relative/--absolute", help="Read --mde as a fraction of the control's rate."),
    alpha: float = typer.Option(0.05, help="Significance level of the A/B test."),
    power: float = typer.Option(0.8, help="Power of the A/B test."),
    correction: str = typer.Option("none", help="Correction in the plan and the analysis: bonferroni, sidak or none."),
    compare: str = typer.Option("best", help="The winner must beat every other arm ('best') or the 'control'."),
    seed: int = typer.Option(0, help="Root random seed."),
    plot: Optional[Path] = typer.Option(None, help="Save the regret curves to this image file."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Run a planned A/B test (explore, then commit) beside bandit strategies on the same click rates."""
    with phase("import"):
        import jax

        from qlearn.bandits import abtest

    rates = _rates(arms)
    if horizon < 1:
        raise QlearnError(f"--horizon must be at least 1 impression, got {horizon}.")
    if runs < 1:
        raise QlearnError(f"--runs must be at least 1, got {runs}.")
    fix = _correction(correction)
    planned = abtest.plan(rates[0], mde, alpha=alpha, power=power, n_arms=len(rates), relative=relative, correction=fix)
    started = time.perf_counter()
    with phase("train"):  # the simulation, its compiling apart
        result = abtest.versus(rates, horizon, runs, _strategy_names(strategies), key=jax.random.key(seed),
                               plan=planned, alpha=alpha, compare=compare, correction=fix)
    wall = time.perf_counter() - started
    if plot is not None:
        from qlearn.analysis.bandit_plots import plot_versus

        plot_versus(result, plot)
    if as_json:
        data = {k: v for k, v in result.items() if k != "curves"}
        return emit_json(stamp({**data, "wall_seconds": wall, "plot": None if plot is None else str(plot)}))
    stamp({})  # for --profile
    table = Table(title=f"A/B test vs bandits: {horizon:,} impressions x {runs} runs, oracle "
                        f"{result['oracle_clicks']:,.0f} clicks", title_justify="left")
    for column in ("strategy", "clicks", "clicks lost (pseudo-regret)", "95% CI", "picks the best ad"):
        table.add_column(column, justify="left" if column == "strategy" else "right")
    rows = [("A/B test", result["ab_test"])] + list(result["strategies"].items())
    for name, row in rows:
        table.add_row(name, f"{row['total_clicks']:,.0f}", f"{row['pseudo_regret']:,.0f}", _ci(row["pseudo_regret_ci"]),
                      f"{row['best_arm_rate']:.1%}")
    console.print(table)
    ab = result["ab_test"]
    console.print(f"The A/B test plans {planned.per_arm:,} impressions per ad ({planned.total:,} in all; "
                  f"{'finished' if ab['finished'] else 'did not finish'} within the horizon) and found a significant "
                  f"winner in {ab['winner_found_rate']:.0%} of runs. {wall:.1f} s.")
    if plot is not None:
        console.print(f"Saved the regret curves to [bold]{plot}[/]")


# -- offline --------------------------------------------------------------------------------------
def policy_from_spec(spec: str, n_actions: int):
    """A strategy name (`thompson`, `epsilon-greedy:0.1`, `linucb:1.0`, `uniform`) as an offline policy."""
    from qlearn.bandits import offline

    name, _, parameter = spec.partition(":")
    name = name.strip().lower()
    if name in ("uniform", "logged-random"):
        return offline.uniform(n_actions)
    if name == "linucb":
        from qlearn.bandits import contextual

        try:
            alpha = float(parameter) if parameter else 1.0
        except ValueError:
            raise QlearnError(f"linucb:{parameter} needs a number, e.g. linucb:1.0.") from None
        return offline.from_contextual(contextual.linucb(alpha), name=spec)
    from qlearn.bandits import strategies

    return offline.from_strategy(strategies.parse(spec), name=spec)


def load_log(source: str, features: Optional[str]):
    """(Log, description) from a CSV path or an `obd:random/all`-style Open Bandit Dataset name."""
    import pandas as pd

    from qlearn.bandits import datasets, offline

    columns = [c.strip() for c in features.split(",") if c.strip()] if features else None
    if source.lower().startswith("obd:") or source.lower() == "obd":
        policy, campaign = datasets.parse_name(source)
        data = datasets.open_bandit(campaign=campaign, behavior_policy=policy)
        log = offline.validate_log(data.frame, features=columns or data.feature_columns, n_actions=data.n_actions)
        return log, f"Open Bandit Dataset {policy}/{campaign}"
    path = Path(source)
    if not path.is_file():
        raise QlearnError(f"{source} is neither a CSV file nor a dataset name such as obd:random/all.")
    try:
        frame = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise QlearnError(f"{source} could not be read as CSV ({first}).") from None
    return offline.validate_log(frame, features=columns), str(path)


@friendly
@timed
def offline_command(
    log_or_dataset: str = typer.Argument(..., metavar="LOG_OR_DATASET",
                                         help="A CSV log (context columns, action, propensity, reward) or obd:random/all."),
    strategies: str = typer.Option(DEFAULT_OFFLINE, help="Policies to evaluate, comma-separated."),
    estimators: str = typer.Option("replay,ips,snips,dr", help="Estimators: replay, ips, snips, dr."),
    model: str = typer.Option("ridge", help="Reward model of the doubly robust estimate: ridge or mean."),
    features: Optional[str] = typer.Option(None, help="Context columns, comma-separated (default: all others; "
                                                      "for obd: the user features and position)."),
    confidence: float = typer.Option(0.95, help="Confidence level of the intervals."),
    seed: int = typer.Option(0, help="Random seed of the policies' choices."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """What each strategy would have earned on logged clicks, beside the logging policy's own click rate."""
    with phase("import"):
        import jax

        from qlearn.bandits import offline

    chosen = [e.strip().lower() for e in estimators.split(",") if e.strip()]
    unknown = [e for e in chosen if e not in offline.ESTIMATORS]
    if unknown or not chosen:
        raise QlearnError(f"--estimators {estimators!r} must be some of {', '.join(offline.ESTIMATORS)}.")
    if model not in offline.REWARD_MODELS:
        raise QlearnError(f"--model {model!r} is not one of {', '.join(offline.REWARD_MODELS)}.")
    if not 0 < confidence < 1:
        raise QlearnError(f"--confidence must lie strictly between 0 and 1, got {confidence:g}.")
    log, description = load_log(log_or_dataset, features)
    policies = {spec: policy_from_spec(spec, log.n_actions) for spec in _strategy_names(strategies)}
    started = time.perf_counter()
    with phase("evaluate"):
        result = offline.evaluate(log, policies, jax.random.key(seed), estimators=chosen, model=model,
                                  confidence=confidence)
    wall = time.perf_counter() - started
    data: dict[str, Any] = {
        "log": description, "rounds": result["rounds"], "n_actions": result["n_actions"],
        "uniform_log": result["uniform_log"], "confidence": confidence, "logged": result["logged"].to_dict(),
        "strategies": {name: {e: est.to_dict() for e, est in per.items()} for name, per in result["policies"].items()},
        "wall_seconds": wall,
    }
    stamp(data)
    if as_json:
        return emit_json(data)
    level = f"{confidence:.0%}"
    table = Table(title=f"{description}: {log.n_rounds:,} rounds, {log.n_actions} ads; click rate per impression, "
                        f"% [{level} interval]", title_justify="left")
    table.add_column("policy")
    for estimator in chosen:
        table.add_column(estimator, justify="right")
    logged = result["logged"]
    table.add_row("logged policy (observed)", *[_cell(logged) for _ in chosen])
    for name, per in result["policies"].items():
        table.add_row(name, *[_cell(per[e]) for e in chosen])
    console.print(table)
    if "replay" in chosen:
        kept = {name: per["replay"].rounds_used for name, per in result["policies"].items()}
        note = "" if result["uniform_log"] else " The log is not uniformly random, so replay is biased: read IPS/DR."
        console.print("Replay kept " + ", ".join(f"{n}: {k:,}" for n, k in kept.items()) + " rounds." + note)


def _pct(ci) -> str:
    return f"[{100 * ci[0]:.2f}, {100 * ci[1]:.2f}]"


def _cell(estimate) -> str:
    if estimate.value != estimate.value:  # nan: replay kept no rounds
        return "no rounds kept"
    return f"{estimate.value:.2%} {_pct(estimate.ci)}"
