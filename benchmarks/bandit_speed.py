"""Bandit speed: qlearn's compiled simulation versus MABWiser (and contextualbandits for LinUCB).

The same problem for every library: Thompson sampling (Beta-Bernoulli) and UCB1 on 10 Bernoulli
arms, horizon 10,000, 1,000 runs, in one process. Speed is decisions (pulls chosen and learned
from) per second.

- qlearn: `simulate.bernoulli`, all runs in one compiled program (compile time excluded).
- MABWiser online: `predict()` then `partial_fit([arm], [reward])`, one decision at a time. This is
  slow, so a subset of decisions is timed and the rate extrapolated (the rate is flat in time).
- MABWiser batched: `predict` 1,000 decisions per call, then one `partial_fit` of those 1,000.
- LinUCB on `contextual.ad_click_simulator()` (5 ads, 11 features): qlearn updates after every
  decision; MABWiser and contextualbandits predict and fit in batches of 1,000.

Each measurement is repeated `--repeats` times in interleaved rounds and the medians reported.
Needs `pip install mabwiser contextualbandits` (a separate venv; qlearn does not depend on them).

    python benchmarks/bandit_speed.py [--repeats 3] [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import qlearn  # noqa: F401  (before jax: splits runs across CPU cores)

import jax
import numpy as np

from qlearn.bandits import contextual, simulate, strategies

N_ARMS, HORIZON, RUNS, BATCH = 10, 10_000, 1_000, 1_000
TARGET_ONLINE, TARGET_BATCHED, TARGET_LINUCB = 300.0, 5.0, 2.0
RATES = np.linspace(0.05, 0.15, N_ARMS)


def qlearn_rate(strategy, horizon, runs, seed):
    result = simulate.bernoulli(RATES, strategy, horizon, runs, jax.random.key(seed))
    return result.decisions_per_second


def mabwiser_policy(name):
    from mabwiser.mab import LearningPolicy

    return LearningPolicy.ThompsonSampling() if name == "thompson" else LearningPolicy.UCB1(alpha=np.sqrt(2))


def mabwiser_online_rate(name, decisions, seed):
    from mabwiser.mab import MAB

    rng = np.random.default_rng(seed)
    mab = MAB(arms=list(range(N_ARMS)), learning_policy=mabwiser_policy(name), seed=seed)
    mab.fit(decisions=list(range(N_ARMS)), rewards=[0] * N_ARMS)
    started = time.perf_counter()
    for _ in range(decisions):
        arm = mab.predict()
        mab.partial_fit([arm], [int(rng.random() < RATES[arm])])
    return decisions / (time.perf_counter() - started)


def mabwiser_batched_rate(name, batches, seed, rates=RATES, batch=BATCH):
    """Decisions/s of one MABWiser bandit on Bernoulli arms `rates`, `batches` x (predict `batch`
    decisions, then one `partial_fit` of them); the bandit's construction is not timed."""
    from mabwiser.mab import MAB

    rates = np.asarray(rates)
    rng = np.random.default_rng(seed)
    mab = MAB(arms=list(range(len(rates))), learning_policy=mabwiser_policy(name), seed=seed)
    mab.fit(decisions=list(range(len(rates))), rewards=[0] * len(rates))
    dummy = np.zeros((batch, 1))
    started = time.perf_counter()
    for _ in range(batches):
        arms = np.asarray(mab.predict(dummy))
        mab.partial_fit(arms, (rng.random(batch) < rates[arms]).astype(int))
    return batches * batch / (time.perf_counter() - started)


def contexts_and_clicks(env, n, seed):
    xs = np.asarray(env.contexts(jax.random.key(seed), n))
    return xs, np.asarray(env.click_probs(xs))


def qlearn_linucb_rate(env, horizon, runs, seed):
    result = contextual.simulate(env, contextual.linucb(1.0), horizon, runs, jax.random.key(seed))
    return result.decisions_per_second


def peer_linucb_rate(env, peer, batches, seed):
    rng = np.random.default_rng(seed)
    xs, probs = contexts_and_clicks(env, batches * BATCH + BATCH, seed)
    features = xs[:, 1:]  # the peers add their own intercept where they do; the bias column is constant
    n_arms = env.n_arms
    warm_arms = np.arange(BATCH) % n_arms
    warm_rewards = (rng.random(BATCH) < probs[np.arange(BATCH), warm_arms]).astype(int)
    if peer == "mabwiser":
        from mabwiser.mab import MAB, LearningPolicy

        model = MAB(arms=list(range(n_arms)), learning_policy=LearningPolicy.LinUCB(alpha=1.0), seed=seed)
        model.fit(warm_arms, warm_rewards, features[:BATCH])
        predict = lambda x: np.asarray(model.predict(x))  # noqa: E731
        learn = lambda x, a, r: model.partial_fit(a, r, x)  # noqa: E731
    else:
        from contextualbandits.online import LinUCB

        model = LinUCB(nchoices=n_arms, alpha=1.0, random_state=seed + 1)
        model.fit(features[:BATCH], warm_arms, warm_rewards)
        predict = lambda x: np.asarray(model.predict(x)).astype(int)  # noqa: E731
        learn = lambda x, a, r: model.partial_fit(x, a, r)  # noqa: E731
    started = time.perf_counter()
    for batch in range(1, batches + 1):
        rows = slice(batch * BATCH, (batch + 1) * BATCH)
        arms = predict(features[rows])
        rewards = (rng.random(BATCH) < probs[rows][np.arange(BATCH), arms]).astype(int)
        learn(features[rows], arms, rewards)
    return batches * BATCH / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="Smaller sizes (a smoke test, not the benchmark).")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    horizon, runs = (1_000, 200) if args.quick else (HORIZON, RUNS)
    online_decisions, batches = (300, 10) if args.quick else (2_000, 100)
    linucb_horizon, linucb_runs = (500, 100) if args.quick else (2_000, 1_000)
    env = contextual.ad_click_simulator()
    samples: dict[str, list[float]] = {}

    def record(name, value):
        samples.setdefault(name, []).append(value)

    for repeat in range(args.repeats):
        for name, strategy in (("thompson", strategies.thompson()), ("ucb1", strategies.ucb1())):
            record(f"{name}/qlearn", qlearn_rate(strategy, horizon, runs, repeat))
            record(f"{name}/mabwiser-online", mabwiser_online_rate(name, online_decisions, repeat))
            record(f"{name}/mabwiser-batched", mabwiser_batched_rate(name, batches, repeat))
        record("linucb/qlearn", qlearn_linucb_rate(env, linucb_horizon, linucb_runs, repeat))
        record("linucb/mabwiser-batched", peer_linucb_rate(env, "mabwiser", batches // 2, repeat))
        record("linucb/contextualbandits-batched", peer_linucb_rate(env, "contextualbandits", batches // 2, repeat))
    medians = {name: statistics.median(values) for name, values in samples.items()}
    report = {"sizes": {"arms": N_ARMS, "horizon": horizon, "runs": runs, "online_decisions_timed": online_decisions,
                        "batches_timed": batches, "linucb_horizon": linucb_horizon, "linucb_runs": linucb_runs},
              "repeats": args.repeats, "decisions_per_second": medians, "ratios": {}, "targets_met": {}}
    for name in ("thompson", "ucb1"):
        online = medians[f"{name}/qlearn"] / medians[f"{name}/mabwiser-online"]
        batched = medians[f"{name}/qlearn"] / medians[f"{name}/mabwiser-batched"]
        report["ratios"][f"{name} vs mabwiser online"] = online
        report["ratios"][f"{name} vs mabwiser batched"] = batched
        report["targets_met"][f"{name} online >= {TARGET_ONLINE:g}x"] = online >= TARGET_ONLINE
        report["targets_met"][f"{name} batched >= {TARGET_BATCHED:g}x"] = batched >= TARGET_BATCHED
    faster = max(medians["linucb/mabwiser-batched"], medians["linucb/contextualbandits-batched"])
    report["ratios"]["linucb vs faster peer"] = medians["linucb/qlearn"] / faster
    report["targets_met"][f"linucb >= {TARGET_LINUCB:g}x faster peer"] = medians["linucb/qlearn"] / faster >= TARGET_LINUCB
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"decisions per second (median of {args.repeats}; MABWiser online timed on {online_decisions:,} decisions "
          f"and extrapolated):")
    for name, value in medians.items():
        print(f"  {name:36s} {value:14,.0f}")
    print("ratios:")
    for name, value in report["ratios"].items():
        print(f"  {name:36s} {value:10,.1f}x")
    for name, met in report["targets_met"].items():
        print(f"  {'PASS' if met else 'FAIL'}  {name}")


if __name__ == "__main__":
    main()
