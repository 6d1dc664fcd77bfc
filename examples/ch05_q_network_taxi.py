"""Chapter 5: the Q-network, a neural network in place of the Q-table (Taxi, then FrozenLake).

The book's Q-network is one bias-free linear layer: the state goes in one-hot, so the layer's
weight matrix W [n_states, n_actions] *is* a Q-table, and Q(s, .) = onehot(s) @ W. It learns by
plain SGD on the squared TD error of the latest transition, with no replay memory and no target
network (qlearn's algo "q-network", `qlearn.agents.dqn.q_network_config`):

    loss = 1/2 (r + gamma max_a' Q(s', a') - Q(s, a))^2,   W <- W - learning_rate * grad

(the target is held fixed; it bootstraps from nothing once the episode terminated). On one-hot
inputs this is exactly chapter 4's tabular Q-learning update with alpha = learning_rate. The
book's own loss is the sum of squares without the 1/2 (`loss="sum-squares"`, preset book-ch5),
whose steps are twice as long.

qlearn trains several seeds at once in one compiled program. For each env this prints the online
return per stretch of training (mean over seeds, exploration included), then the greedy policy's
exact expected return per seed (`qlearn.evaluate`: dynamic programming on the env's transition
table under its time limit; each seed is judged with its best parameters of the greedy checks made
during training) beside the random baseline and the exact optimum, and saves the returns per
episode (mean over seeds, 100-episode moving average, 95% bootstrap band) as a plot
(`--plot FILE`, default ch05_q_network.png).

What works (checked with this script, 4 seeds; see the printed output):

- Taxi-v4 with the chapter's numbers, gamma 0.9, learning_rate 0.1, epsilon 0.1, 10,000 episodes:
  every seed's greedy policy reaches the exact optimum 7.93 (random: -771). The online return of
  the last episodes stays lower (about 2.3) because 10% of the actions are still random.
- FrozenLake-v1 (slippery 4x4) with gamma 0.99, learning_rate 0.1, epsilon 0.1: the greedy success
  rate reaches 0.71-0.74 against the optimum 0.744 within the 100-step limit (random: 0.014).
  Training stops early once every seed's greedy policy scores Gymnasium's threshold 0.70 over 100
  evaluation episodes, after about 2,200 episodes (4 seeds).

    python examples/ch05_q_network_taxi.py [--quick] [--plot FILE]
"""

from __future__ import annotations

import argparse

import qlearn  # (before jax: splits lanes across CPU cores)

import numpy as np

from qlearn.analysis import plots, stats
from qlearn.training import TrainConfig, train

WINDOW = 100
# (env, settings, learning rate): qlearn's numbers, not the book's (preset book-ch5 holds those); Taxi
# is the chapter's env, FrozenLake the classic Q-network one.
PARTS = (
    ("Taxi-v4", dict(gamma=0.9, epsilon=0.1), 0.1),
    ("FrozenLake-v1", dict(gamma=0.99, epsilon=0.1), 0.1),
)


def learning_curve_rows(matrix: np.ndarray, stretches: int = 10) -> list[tuple[int, int, float, float]]:
    """(first, last episode, mean return, worst seed's mean) of each stretch; matrix [seeds, episodes]."""
    edges = np.linspace(0, matrix.shape[1], stretches + 1).round().astype(int)
    rows = []
    for start, end in zip(edges[:-1], edges[1:]):
        if end > start:
            per_seed = matrix[:, start:end].mean(axis=1)
            rows.append((start + 1, end, float(per_seed.mean()), float(per_seed.min())))
    return rows


def run_part(env_id: str, numbers: dict, learning_rate: float, seeds: int, episodes: int, eval_episodes: int):
    """Train, print the curve and the evaluation; ([seeds, episodes] returns, report)."""
    config = TrainConfig(env=env_id, algo="q-network", seeds=seeds, episodes=episodes, **numbers)
    result = train(config, learning_rate=learning_rate)
    matrix = plots.episode_matrix(result.metrics_frame())[0]
    print(f"\n{env_id}: Q-network, gamma {numbers['gamma']}, learning_rate {learning_rate}, "
          f"epsilon {numbers['epsilon']}, {seeds} seeds")
    print(f"  trained {matrix.shape[1]:,} episodes per seed ({result.env_steps:,} env steps in all) in "
          f"{result.train_seconds:.1f} s (+ {result.compile_seconds:.1f} s compiling)"
          + (", stopped early: every seed's greedy policy met the solved threshold" if result.stopped_early else ""))
    print("  online return while training (exploration included), mean over seeds:")
    print(f"  {'episodes':>15}  {'mean return':>11}  {'worst seed':>10}")
    for first, last, mean, worst in learning_curve_rows(matrix):
        print(f"  {f'{first:,}-{last:,}':>15}  {mean:>11.3f}  {worst:>10.3f}")

    report = qlearn.evaluate(result, episodes=eval_episodes)
    exact = np.asarray(report["per_seed_exact_mean_return"])
    optimum, random_return = report["optimal"]["horizon_optimum"], report["random"]["mean_return"]
    print("  greedy policy (each seed's best parameters), exact expected return:")
    print("    per seed " + " ".join(f"{value:.3f}" for value in exact))
    print(f"    greedy exact return {exact.mean():.3f}  (worst seed {exact.min():.3f}; "
          f"simulated over {eval_episodes} episodes: {report['mean_return']:.3f})")
    print(f"    random baseline {random_return:.3f}   optimum {optimum:.3f}   "
          f"gap to optimum {report['gap_to_optimum']:.3f}")
    return matrix, report


def save_plot(parts: dict[str, tuple[np.ndarray, dict]], path: str) -> None:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 4))
    for ax, (env_id, (matrix, report)) in zip(figure.subplots(1, len(parts)), parts.items()):
        curve = stats.sample_efficiency_curve(matrix, window=WINDOW, points=100, statistic=stats.mean, reps=500)
        ax.plot(curve.x, curve.value, color=plots.COLORS[0], label=f"Q-network, mean of {matrix.shape[0]} seeds")
        ax.fill_between(curve.x, curve.low, curve.high, color=plots.COLORS[0], alpha=0.2, linewidth=0,
                        label="95% bootstrap band")
        ax.axhline(report["optimal"]["horizon_optimum"], color=plots.COLORS[2], linestyle="--", label="optimum")
        ax.axhline(report["random"]["mean_return"], color=plots.COLORS[1], linestyle=":", label="random policy")
        ax.set_title(f"{env_id}: online return per episode, {WINDOW}-episode moving average", fontsize=9)
        ax.set_xlabel("episode")
        ax.set_ylabel("return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    plots.save(figure, path)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer seeds and episodes (a smoke test)")
    parser.add_argument("--plot", default="ch05_q_network.png", help="PNG file for the learning curves")
    args = parser.parse_args(argv)
    seeds, episodes, eval_episodes = (2, 3000, 100) if args.quick else (4, 10_000, 1000)
    parts = {}
    for env_id, numbers, learning_rate in PARTS:
        parts[env_id] = run_part(env_id, numbers, learning_rate, seeds, episodes, eval_episodes)
    save_plot(parts, args.plot)
    print(f"\nlearning curves saved to {args.plot}")


if __name__ == "__main__":
    main()
