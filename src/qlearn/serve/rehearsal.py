"""`qlearn bandit simulate --against URL`: drive a running server with the simulator's arms.

For each strategy an experiment is created on the server, and `horizon` impressions are played
one after another: a decision, then a Bernoulli click drawn from the chosen arm's rate, reported
as its reward. The served run's pseudo-regret (the sum of mu* - mu_chosen) is printed beside
the in-process simulation of the same strategy on the same arms (`qlearn.bandits.simulate`).
The API key comes from $QLEARN_SERVE_KEY (an admin key: it creates the experiments).
"""

from __future__ import annotations

import time

import numpy as np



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
