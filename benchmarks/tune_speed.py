"""Tuning speed: a 4x4 grid of alpha x gamma with 8 seeds on Taxi (128 trainings of 5,000 episodes).

In one process:

(a) sequential: the 128 trainings one after another with qlearn's single-run path,
    `train(TrainConfig(alpha=a, gamma=g, seeds=1, seed=s, episodes=5000))` per config and seed.
    Every call compiles its own program (a new agent is a new closure to JAX), and that compile
    time is INCLUDED, as a user running them one by one would pay it;
(b) vmap: the same 128 trainings as ONE `qlearn.tune.tune(backend="vmap")` call (one compiled
    program, 128 lanes), including compiling, scoring and writing the 16 trial run folders;
(c) Optuna: 16 TPE trials of 8 seeds (one program per trial; median pruning on);
(d) Ray: the 16 configs as Ray tasks of vmapped batches on a local Ray instance.

(a) runs in a subprocess of its own with `QLEARN_NO_CACHE=1`: qlearn's compilation cache is on by
default, and without that every single run after the first would load its program from the cache,
which is not what a user running 128 fresh programs of 128 shapes pays (the cache is what makes
Optuna/Ray trials after the first cheap to compile, in (c) and (d)). `--sequential N` times only N of
the 128 single runs, spread evenly over the grid, and extrapolates linearly (printed as such).

    python benchmarks/tune_speed.py [--episodes 5000] [--sequential 128] [--repeats 1] [--json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import qlearn  # noqa: F401  (before jax: it sets XLA_FLAGS to split lanes across CPU cores)

from qlearn.training import TrainConfig, train

ALPHAS = [0.1, 0.3, 0.6, 0.9]
GAMMAS = [0.6, 0.8, 0.9, 0.99]
SEEDS = 8


def sequential(episodes: int, limit: int) -> dict:
    """The single-run path, one training per (config, seed); compile time included."""
    every = list(itertools.product(ALPHAS, GAMMAS, range(SEEDS)))
    runs = every[::max(1, len(every) // limit)][:limit]  # spread over the grid: alpha decides episode lengths
    started = time.perf_counter()
    compile_seconds = 0.0
    for alpha, gamma, seed in runs:
        result = train(TrainConfig(env="Taxi-v4", alpha=alpha, gamma=gamma, epsilon=0.1, seeds=1, seed=seed,
                                   episodes=episodes, eval_episodes=0))
        compile_seconds += result.compile_seconds
    wall = time.perf_counter() - started
    total = len(list(itertools.product(ALPHAS, GAMMAS, range(SEEDS))))
    return {"timed_runs": len(runs), "wall_seconds_timed": wall, "compile_seconds_timed": compile_seconds,
            "wall_seconds": wall * total / len(runs), "extrapolated": len(runs) < total}


def sequential_uncached(episodes: int, limit: int) -> dict:
    """`sequential` in a fresh process with qlearn's compilation cache off (an honest baseline)."""
    env = {**os.environ, "QLEARN_NO_CACHE": "1"}
    done = subprocess.run([sys.executable, __file__, "--sequential-only", "--episodes", str(episodes),
                           "--sequential", str(limit)], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


def tuned(backend: str, episodes: int, root: Path, **kwargs) -> dict:
    from qlearn.tune import tune

    started = time.perf_counter()
    result = tune("Taxi-v4", "q-learning", {"alpha": ALPHAS, "gamma": GAMMAS}, seeds=SEEDS, episodes=episodes,
                  backend=backend, out=root / backend, overwrite=True, eval_episodes=100, epsilon=0.1, **kwargs)
    return {"wall_seconds": time.perf_counter() - started, "best": result.best.params,
            "best_iqm": result.best.iqm, "best_ci": list(result.best.ci), **{k: v for k, v in result.info.items()
                                                                            if k in ("pruned", "tasks")}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=5000)
    parser.add_argument("--sequential", type=int, default=128, help="single runs to time (extrapolated to 128)")
    parser.add_argument("--repeats", type=int, default=1, help="repeats of the vmap run (median reported)")
    parser.add_argument("--skip", nargs="*", default=[], choices=["optuna", "ray"])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--sequential-only", action="store_true", help=argparse.SUPPRESS)  # leg (a)'s process
    args = parser.parse_args()
    if args.sequential_only:
        print(json.dumps(sequential(args.episodes, args.sequential)))
        return
    report = {"episodes": args.episodes, "grid": {"alpha": ALPHAS, "gamma": GAMMAS}, "seeds": SEEDS}
    report["sequential"] = sequential_uncached(args.episodes, args.sequential)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        walls = [tuned("vmap", args.episodes, root) for _ in range(args.repeats)]
        report["vmap"] = {**walls[-1], "wall_seconds": statistics.median(w["wall_seconds"] for w in walls),
                          "repeats": args.repeats}
        if "optuna" not in args.skip:
            report["optuna"] = tuned("optuna", args.episodes, root, n_trials=len(ALPHAS) * len(GAMMAS))
        if "ray" not in args.skip:
            report["ray"] = tuned("ray", args.episodes, root)
    report["ratio_sequential_over_vmap"] = report["sequential"]["wall_seconds"] / report["vmap"]["wall_seconds"]
    if args.json:
        print(json.dumps(report, indent=2))
        return
    seq = report["sequential"]
    note = f" (extrapolated from {seq['timed_runs']} runs)" if seq["extrapolated"] else ""
    print(f"128 trainings of {args.episodes:,} episodes on Taxi (4x4 alpha x gamma, 8 seeds):")
    print(f"  one after another, train(seeds=1), compiling included: {seq['wall_seconds']:8.1f} s{note}")
    print(f"  one vmapped program (qlearn tune --backend vmap):        {report['vmap']['wall_seconds']:8.1f} s")
    print(f"  ratio: {report['ratio_sequential_over_vmap']:.1f}x (target >= 10x)")
    for backend in ("optuna", "ray"):
        if backend in report:
            print(f"  {backend:7s} ({'16 TPE trials' if backend == 'optuna' else 'batched Ray tasks'}):"
                  f"                         {report[backend]['wall_seconds']:8.1f} s")


if __name__ == "__main__":
    main()
