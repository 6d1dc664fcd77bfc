"""Chapter 7: choosing which of five ads to show, from a random baseline to Thompson sampling.

As in the book, the clicks are simulated up front as a pandas DataFrame, one column per ad and one
row per impression (1 = clicked), and every strategy replays that same table: at step t the shown
ad's cell in row t is the reward. First the random baseline, then epsilon-greedy, then UCB1 and
Thompson sampling. qlearn runs many replays at once (the strategies' own randomness differs per
run) in one compiled program, prints clicks, regret against always showing the best ad, and saves
a regret plot.

    python examples/ch07_ad_clicks.py [--quick] [--plot ch07_regret.png]
"""

from __future__ import annotations

import argparse

import qlearn  # noqa: F401  (before jax: splits runs across CPU cores)

import jax
import numpy as np
import pandas as pd

from qlearn.bandits import arms, strategies
from qlearn.bandits import simulate as sim
from qlearn.cli.bandit import regret_plot

RATES = {"ad_1": 0.10, "ad_2": 0.11, "ad_3": 0.12, "ad_4": 0.09, "ad_5": 0.105}


def click_table(impressions: int, seed: int = 0) -> pd.DataFrame:
    """The book's DataFrame: one row per impression, one 0/1 column per ad."""
    rng = np.random.default_rng(seed)
    return pd.DataFrame({ad: (rng.random(impressions) < rate).astype(int) for ad, rate in RATES.items()})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Fewer impressions and runs (a smoke test).")
    parser.add_argument("--plot", default="ch07_regret.png", help="Where to save the regret plot.")
    args = parser.parse_args()
    impressions, runs = (2_000, 20) if args.quick else (20_000, 200)
    clicks = click_table(impressions)
    print(f"{impressions:,} impressions of {len(RATES)} ads; observed click rates:")
    print(clicks.mean().round(4).to_string())
    bandit = arms.from_table(clicks)
    best = clicks.sum().max()
    print(f"best single ad ({clicks.sum().idxmax()}) would get {best:,} clicks\n")
    chosen = {"random": strategies.random(), "epsilon-greedy:0.1": strategies.epsilon_greedy(0.1),
              "ucb1": strategies.ucb1(), "thompson": strategies.thompson()}
    results = {}
    print(f"{'strategy':20s} {'clicks':>10s} {'regret':>10s} {'best-ad share':>14s}")
    for index, (name, strategy) in enumerate(chosen.items()):
        result = sim.run(bandit, strategy, impressions, runs, jax.random.key(index))
        results[name] = result
        share = result.pulls[:, int(np.argmax(clicks.mean().to_numpy()))].mean() / impressions
        print(f"{name:20s} {result.total_reward.mean():10,.1f} {result.pseudo_regret.mean():10,.1f} {share:14.1%}")
    regret_plot(results, None, args.plot, f"five ads, {impressions:,} impressions, {runs} replays")
    print(f"\nregret plot saved to {args.plot}")


if __name__ == "__main__":
    main()
