"""Chapter 6: a deep Q-network on the cart-pole, first without and then with experience replay.

The book's agent (Keras in the book, Flax here), as the `book-ch6` presets read it from
`qlearn.book`: observations [4] go through two hidden layers of 24 ReLU units to one Q-value per
action [2]; Adam on the mean squared TD error (the book does not print Adam's rate: 1e-3 is
qlearn's choice); gamma 1; epsilon starts at 1 and is multiplied by 0.99 after every episode. There
is no target network: targets bootstrap from the network being trained. The update is the one the
book prints, `alpha * (reward + gamma * max Q(s'))` with alpha 0.1 (the reward alone, learned as
-1, where the pole falls), so the values are discounted by 0.1 a step and the agent looks about two
steps ahead (docs/tutorials/dqn.md says why qlearn's own DQN differs).

- Without replay (preset "book-ch6") the network takes one gradient step on each transition as it
  comes. Consecutive transitions are strongly correlated and each is seen once.
- With replay (preset "book-ch6-replay") every transition goes into a memory of the last 2,000, and
  every step trains on a random batch of 32 from it (sizes the book does not print: qlearn's).

qlearn trains several seeds of each in one compiled program. This prints the online score per
stretch of episodes (mean over seeds; exploration included), then the greedy evaluation of each
seed. While training, qlearn checks every seed's greedy policy on 100 episodes after each chunk of
env steps and keeps its best parameters; `qlearn.evaluate` plays those on 100 fresh episodes.
"Solved" is Gymnasium's mean return >= 475 over 100 episodes; once every seed of a variant has
been solved at a check, that variant stops training. Both variants' scores per episode (mean over
seeds, 20-episode moving average, 95% bootstrap band) are saved as one plot (`--plot FILE`,
default ch06_dqn_cartpole.png). The presets train 1,000 episodes (the book prints no budget).
The tuned `cartpole` preset (examples/dqn_variants_cartpole.py) is qlearn's own DQN, which solves it.

    python examples/ch06_dqn_cartpole.py [--quick] [--plot FILE]
"""

from __future__ import annotations

import argparse

import qlearn  # (before jax: splits lanes across CPU cores)

import numpy as np

from qlearn.analysis import plots, stats
from qlearn.presets import apply_preset
from qlearn.training import TrainConfig, train

VARIANTS = {"without replay": "book-ch6", "with replay": "book-ch6-replay"}
WINDOW = 20


def run_variant(name: str, preset: str, seeds: int, episodes: int | None):
    """Train one preset on `seeds` seeds (`episodes`: None keeps the preset's); (result, report)."""
    config = apply_preset(TrainConfig(env="CartPole-v1", algo="dqn", seeds=seeds), preset)
    result = train(config) if episodes is None else train(config, episodes=episodes)
    report = qlearn.evaluate(result, episodes=100)
    return result, report


def per_episode(result) -> np.ndarray:
    """[seeds, episodes] online return per episode (cut to the seed with the fewest episodes)."""
    return plots.episode_matrix(result.metrics_frame())[0]


def print_variant(name: str, preset: str, result, report) -> None:
    matrix = per_episode(result)
    done = result.episodes_done
    print(f"\n{name} (preset {preset}): {result.config.seeds} seeds, {int(done.min()):,}-{int(done.max()):,} "
          f"episodes each, {result.env_steps:,} env steps in {result.train_seconds:.1f} s "
          f"(+ {result.compile_seconds:.1f} s compiling)" + (", stopped early: every seed solved" if result.stopped_early else ""))
    print(f"  {'episodes':>11}  {'mean score':>10}  {'best seed':>9}")
    edges = np.linspace(0, matrix.shape[1], 11).round().astype(int)
    for start, end in zip(edges[:-1], edges[1:]):
        per_seed = matrix[:, start:end].mean(axis=1)
        print(f"  {f'{start + 1}-{end}':>11}  {per_seed.mean():>10.1f}  {per_seed.max():>9.1f}")
    late = matrix[:, -min(50, matrix.shape[1]):].mean()
    print(f"  late online score (last 50 episodes, mean of seeds) {late:.1f}")
    per_seed = np.asarray(report["per_seed_mean_return"])
    solved = [int(step) if step >= 0 else None for step in result.solved_step]
    print("  greedy evaluation, best parameters, 100 fresh episodes per seed: "
          + " ".join(f"{value:.1f}" for value in per_seed))
    print(f"    greedy mean return {per_seed.mean():.1f}   random baseline {report['random']['mean_return']:.1f}   "
          f"solved (>= 475) {sum(v >= 475 for v in per_seed)} of {len(per_seed)} seeds")
    print("    env steps to first solve per seed: " + ", ".join("-" if s is None else f"{s:,}" for s in solved))


def save_plot(matrices: dict[str, np.ndarray], random_return: float, path: str) -> None:
    curves = {f"{name} (mean of {matrix.shape[0]} seeds)":
              stats.sample_efficiency_curve(matrix, window=WINDOW, points=200, statistic=stats.mean, reps=500)
              for name, matrix in matrices.items()}
    figure = plots.plot_learning_curves(
        curves, ylabel="score (return) per episode",
        title=f"CartPole-v1, the book's DQN: online score per episode, {WINDOW}-episode moving average, 95% band")
    ax = figure.axes[0]
    ax.axhline(500, color="grey", linestyle="--", linewidth=1, label="maximum 500")
    ax.axhline(random_return, color="black", linestyle=":", linewidth=1, label="random policy")
    ax.title.set_fontsize(8)
    ax.legend(loc="upper left", fontsize=8)
    plots.save(figure, path)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds, 200 episodes (a smoke test)")
    parser.add_argument("--plot", default="ch06_dqn_cartpole.png", help="PNG file for the scores per episode")
    args = parser.parse_args(argv)
    seeds, episodes = (2, 200) if args.quick else (4, None)
    matrices, random_return = {}, None
    for name, preset in VARIANTS.items():
        result, report = run_variant(name, preset, seeds, episodes)
        print_variant(name, preset, result, report)
        matrices[name] = per_episode(result)
        random_return = report["random"]["mean_return"]
    save_plot(matrices, random_return, args.plot)
    print(f"\nscores per episode saved to {args.plot}")


if __name__ == "__main__":
    main()
