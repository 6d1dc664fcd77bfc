"""`qlearn bandit simulate --against URL`: drive a running server with the simulator's arms.

For each strategy an experiment is created on the server, and `horizon` impressions are played
one after another: a decision, then a Bernoulli click drawn from the chosen arm's rate, reported
as its reward. The served run's pseudo-regret (the sum of mu* - mu_chosen) is printed beside
the in-process simulation of the same strategy on the same arms (`qlearn.bandits.simulate`).
The API key comes from $QLEARN_SERVE_KEY (an admin key: it creates the experiments).
"""

from __future__ import annotations

import os
import time

import numpy as np

from qlearn.errors import QlearnError


def served_run(client, name: str, rates: np.ndarray, strategy: str, horizon: int, seed: int) -> dict:
    """One served run: create experiment `name`, play `horizon` impressions, return its regret."""
    arms = [f"arm-{i}" for i in range(len(rates))]
    client.create_experiment(name, arms, strategy, reward_wait_seconds=86_400.0)
    rng = np.random.default_rng(seed)
    regret, clicks, pulls = 0.0, 0, np.zeros(len(rates), int)
    started = time.perf_counter()
    for _ in range(horizon):
        decision = client.decide(name)
        arm = decision["arm_index"]
        click = int(rng.random() < rates[arm])
        client.reward(decision["decision_id"], click)
        regret += rates.max() - rates[arm]
        clicks += click
        pulls[arm] += 1
    seconds = time.perf_counter() - started
    return {"experiment": name, "regret": regret, "clicks": clicks, "pulls": pulls.tolist(),
            "best_arm_share": float(pulls[rates.argmax()] / horizon), "seconds": seconds,
            "impressions_per_second": horizon / max(seconds, 1e-9)}


def rehearse(url: str, key: str, rates, strategies: list[str], horizon: int, runs: int, seed: int = 0,
             prefix: str | None = None) -> dict:
    """Served regret beside the in-process simulation (mean over `runs` runs) of each strategy."""
    import jax

    from qlearn.bandits import simulate
    from qlearn.bandits import strategies as strategies_lib
    from qlearn.serve.client import Client

    rates = np.asarray(rates, np.float64)
    prefix = prefix or f"rehearsal-{int(time.time())}"
    results = {}
    with Client(url, key) as client:
        for index, spec in enumerate(strategies):
            served = served_run(client, f"{prefix}-{index}", rates, spec, horizon, seed + index)
            simulated = simulate.bernoulli(list(rates), strategies_lib.parse(spec), horizon, runs,
                                           jax.random.fold_in(jax.random.key(seed), index))
            low, high = simulate.regret_ci(simulated.pseudo_regret)
            results[spec] = {"served": served, "simulated_regret": float(simulated.pseudo_regret.mean()),
                             "simulated_regret_ci": [low, high],
                             "simulated_regret_sd": float(simulated.pseudo_regret.std(ddof=1)) if runs > 1 else 0.0}
    return {"url": url, "arms": rates.tolist(), "horizon": horizon, "runs": runs, "strategies": results}


def rehearse_command(url: str, arms: str | None, strategies_text: str, horizon: int, runs: int, seed: int,
                     as_json: bool) -> None:
    """The `--against` branch of `qlearn bandit simulate`: run, then print a table or JSON."""
    from rich.table import Table

    from qlearn.bandits.arms import check_rates
    from qlearn.cli_common import console, emit_json

    if arms is None:
        raise QlearnError("--against needs --arms with the click rates to simulate, e.g. --arms 0.10,0.12,0.20.")
    key = os.environ.get("QLEARN_SERVE_KEY")
    if not key:
        raise QlearnError("--against needs an admin API key in $QLEARN_SERVE_KEY "
                          "(create one with qlearn serve keys create --role admin).")
    specs = [s.strip() for s in strategies_text.split(",") if s.strip()]
    try:
        numbers = [float(part) for part in arms.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"--arms {arms!r} is not a comma-separated list of click rates such as 0.10,0.12.") from None
    rates = check_rates(numbers)
    summary = rehearse(url, key, rates, specs, horizon, runs, seed)
    if as_json:
        return emit_json(summary)
    table = Table(title=f"served at {url} beside in-process ({runs:,} runs) x {horizon:,} impressions",
                  title_justify="left")
    for column in ("strategy", "served regret", "simulated regret (95% CI)", "best-arm share", "impressions/s"):
        table.add_column(column, justify="left" if column == "strategy" else "right")
    for spec, row in summary["strategies"].items():
        low, high = row["simulated_regret_ci"]
        table.add_row(spec, f"{row['served']['regret']:,.1f}", f"{row['simulated_regret']:,.1f} ({low:,.1f}-{high:,.1f})",
                      f"{row['served']['best_arm_share']:.1%}", f"{row['served']['impressions_per_second']:,.0f}")
    console.print(table)
