"""Which of gym's algorithmic tasks tabular Q-learning solves, with and without memory.

For every task and history length K (0: the bare observation; K >= 1: `observation_history(env, K)`,
the last K observations and the last action), Q-learning trains a small grid (alpha x gamma, with
optimistic initial values 1.0 and epsilon 0.1 decaying 0.995 per episode) on 4 seeds, and the best
grid point is reported: how many seeds reach gym's criterion (mean return >= the task's
reward_threshold over 100 consecutive episodes), after how many episodes (median over the seeds
that did), the tape length the curriculum reached (median `min_length` at the end) and the best
100-episode mean return of the median seed.

    python benchmarks/algorithmic_tabular.py [--episodes 5000] [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

import qlearn
from qlearn.envs import observation_history
from qlearn.envs.algorithmic import TASKS

SEEDS = 4
GRID = dict(alpha=[0.05, 0.1], gamma=[0.5, 0.9], initial_q=1.0, epsilon=0.1, epsilon_decay=0.995, epsilon_min=0.0)


def first_solved(returns: np.ndarray, threshold: float) -> int | None:
    """The episode (1-based) that ends the first 100 whose mean reaches `threshold`, or None."""
    means = np.convolve(returns, np.ones(100) / 100, "valid")
    hits = np.flatnonzero(means >= threshold)
    return int(hits[0]) + 100 if hits.size else None


def measure(task_id: str, k: int, episodes: int) -> dict:
    env = qlearn.make(task_id)
    threshold = env.spec.reward_threshold
    if k:
        env = observation_history(env, k)
    began = time.perf_counter()
    result = qlearn.train(env=env, episodes=episodes, seeds=SEEDS, **GRID)
    seconds = time.perf_counter() - began
    frame = result.metrics_frame()
    state = result.lanes.env_state
    min_lengths = np.asarray((state.inner if k else state).min_length).reshape(-1)
    points = []
    for p, point_rows in frame.groupby("point"):
        solved, best = [], []
        for _, rows in point_rows.groupby("seed"):
            returns = rows.sort_values("episode")["return"].to_numpy()
            solved.append(first_solved(returns, threshold))
            best.append(float(np.convolve(returns, np.ones(100) / 100, "valid").max()))
        lengths = [int(v) for v in min_lengths[p * SEEDS:(p + 1) * SEEDS]]
        hit = [s for s in solved if s is not None]
        points.append({"alpha": result.points[p]["alpha"], "gamma": result.points[p]["gamma"],
                       "seeds_solved": len(hit), "median_episodes_to_solve": statistics.median(hit) if hit else None,
                       "median_min_length": statistics.median(lengths), "median_best_mean": round(statistics.median(best), 2),
                       "per_seed_solved_at": solved})
    best_point = max(points, key=lambda r: (r["seeds_solved"], -(r["median_episodes_to_solve"] or 1e9), r["median_best_mean"]))
    return {"task": task_id, "k": k, "n_states": env.spec.n_states, "threshold": threshold, "episodes": episodes,
            "seconds": round(seconds, 1), **best_point}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5000)
    parser.add_argument("--histories", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--quick", action="store_true", help="Copy-v0 only, K 0 and 1, 300 episodes")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.tasks, args.histories, args.episodes = ["Copy-v0"], [0, 1], 300
    rows = [measure(task_id, k, args.episodes) for task_id in args.tasks for k in args.histories]
    if args.json:
        print(json.dumps({"episodes": args.episodes, "seeds": SEEDS, "grid": GRID, "rows": rows}))
        return 0
    print(f"{'task':22} {'K':>2} {'states':>7} {'solved':>7} {'episodes':>9} {'tape':>5} {'best mean':>10}")
    for r in rows:
        episodes = "-" if r["median_episodes_to_solve"] is None else f"{r['median_episodes_to_solve']:.0f}"
        print(f"{r['task']:22} {r['k']:>2} {r['n_states']:>7} {r['seeds_solved']:>5}/{SEEDS} {episodes:>9} "
              f"{r['median_min_length']:>5.0f} {r['median_best_mean']:>10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
