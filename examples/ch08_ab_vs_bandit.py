"""Chapter 8: A/B testing versus bandit testing on five ads.

Five ads with click rates 0.10 (the control), 0.11, 0.12, 0.09 and 0.105, and 100,000 impressions.

A classic A/B/n test first plans its sample size: to detect a 10% relative lift over the control
(0.10 -> 0.11) at a two-sided 5% significance level with 80% power, a pooled two-proportion
z-test needs 14,751 impressions per ad, 73,755 in all (with a Bonferroni correction over the four
comparisons with the control it would need 20,958 per ad: more than the whole horizon). It splits
the traffic evenly until then, analyses (the best-observed ad wins if it beats every other ad at
p < 0.05, otherwise the control stays) and shows the winner for the remaining impressions. Every
impression of the test that goes to a worse ad is a click lost: about 1,100 during the test, and
more when no winner is found (0.11 against 0.12 is hard to tell apart), about 1,200 in all.

A bandit (Thompson sampling, epsilon-greedy) learns while it earns: it moves traffic to the
better ads as evidence comes in, and loses far fewer clicks (Thompson sampling about 170).

This prints the plan, one simulated test's analysis, then the clicks lost (pseudo-regret: the
expected clicks lost to always showing the best ad) and how often each ends on the best ad, and
saves the regret curves (`--plot FILE`, default ch08_ab_vs_bandit.png).

    python examples/ch08_ab_vs_bandit.py [--quick] [--plot FILE]
"""

from __future__ import annotations

import argparse

import qlearn  # noqa: F401  (before jax: splits lanes across CPU cores)

import jax
import numpy as np

from qlearn.analysis.bandit_plots import plot_versus
from qlearn.bandits import abtest

RATES = [0.10, 0.11, 0.12, 0.09, 0.105]
NAMES = ["ad A (control)", "ad B", "ad C", "ad D", "ad E"]
HORIZON = 100_000
STRATEGIES = ["thompson", "epsilon-greedy:0.1"]


def show_plan() -> abtest.Plan:
    planned = abtest.plan(RATES[0], 0.10, relative=True, n_arms=len(RATES), correction=None)
    bonferroni = abtest.plan(RATES[0], 0.10, relative=True, n_arms=len(RATES), correction="bonferroni")
    print(f"A/B/n test plan: detect {RATES[0]:.2f} -> {planned.target_rate:.2f} at alpha 0.05, power 0.8")
    print(f"  sample size per ad        {planned.per_arm:,}  ({planned.total:,} impressions in all)")
    print(f"  with Bonferroni (4 tests) {bonferroni.per_arm:,}  ({bonferroni.total:,}: more than the "
          f"{HORIZON:,} impressions there are)")
    return planned


def show_one_test(planned: abtest.Plan, seed: int = 7) -> None:
    clicks = np.random.default_rng(seed).binomial(planned.per_arm, RATES)
    result = abtest.analyse(clicks, [planned.per_arm] * len(RATES), compare="best", correction=None, names=NAMES)
    print(f"\nOne simulated test, {planned.per_arm:,} impressions per ad:")
    for arm in result["arms"]:
        print(f"  {arm['arm']:<15} {arm['clicks']:>6,.0f} clicks  rate {arm['rate']:.4f}  "
              f"95% CI [{arm['ci'][0]:.4f}, {arm['ci'][1]:.4f}]")
    for row in result["comparisons"]:
        print(f"  {row['versus']} vs {row['arm']:<15} z {-row['z']:5.2f}  p {row['p_value']:.4f}"
              f"{'  significant' if row['significant'] else ''}")
    print(f"  winner: {result['winner'] or 'none (keep the control)'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Few runs (a smoke test).")
    parser.add_argument("--plot", default="ch08_ab_vs_bandit.png", help="Where to save the regret curves.")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    runs = 10 if args.quick else 300

    planned = show_plan()
    show_one_test(planned)
    result = abtest.versus(RATES, HORIZON, runs, STRATEGIES, key=jax.random.key(args.seed), plan=planned)
    print(f"\n{HORIZON:,} impressions x {runs} runs; the oracle (always ad C) expects "
          f"{result['oracle_clicks']:,.0f} clicks")
    print(f"  {'':<20} {'clicks':>8} {'clicks lost':>12} {'95% CI':>18} {'best-ad rate':>13}")
    for name, row in [("A/B test", result["ab_test"]), *result["strategies"].items()]:
        low, high = row["pseudo_regret_ci"]
        print(f"  {name:<20} {row['total_clicks']:>8,.0f} {row['pseudo_regret']:>12,.0f} "
              f"{f'[{low:,.0f}, {high:,.0f}]':>18} {row['best_arm_rate']:>12.1%}")
    ab = result["ab_test"]
    print(f"The A/B test found a significant winner in {ab['winner_found_rate']:.0%} of runs; "
          f"{ab['test_impressions']:,} impressions went to testing.")
    plot_versus(result, args.plot)
    print(f"Saved the regret curves to {args.plot}")


if __name__ == "__main__":
    main()
