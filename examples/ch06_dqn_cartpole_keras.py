"""Chapter 6: the book's Keras DQN on CartPole-v1, trained by qlearn's compiled loop.

The chapter's network, written in Keras exactly as the book does,

    Dense(24, relu) -> Dense(24, relu) -> Dense(2, linear)      # 4 observations in, Q of 2 actions

learns as qlearn's "book-ch6-replay" preset has it (read from `qlearn.book`): Adam on the MSE of
the TD error, gamma 1, epsilon from 1 decaying by 0.99 per episode, the book's update (the target
scaled by its alpha 0.1, -1 learned where the pole falls) and the experience replay the chapter
adds, with sizes the book does not print (qlearn's: a 2,000-transition memory sampled in batches
of 32, Adam at 1e-3). qlearn runs the Keras model on its
JAX backend (`KerasQNetwork`, `pip install 'qlearn[keras]'`) inside the same jitted, vmapped
program as its own networks, so every seed trains at once, each from its own initial weights.

This prints, per seed, the mean return of the last training episodes (exploration included) and
the greedy return of the best parameters found during training, beside the random baseline and
Gymnasium's "solved" threshold (475); `--plot FILE` saves the training curves.

    python examples/ch06_dqn_cartpole_keras.py [--quick] [--plot FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import os

os.environ["KERAS_BACKEND"] = "jax"  # Keras reads it once, when it is first imported

import qlearn  # noqa: E402  (before jax: splits lanes across CPU cores)

import keras  # noqa: E402
import numpy as np  # noqa: E402

from qlearn.agents.keras_network import KerasQNetwork  # noqa: E402
from qlearn.presets import apply_preset  # noqa: E402
from qlearn.training import TrainConfig, train  # noqa: E402

SMOOTH = 20


def book_network(n_observations: int = 4, n_actions: int = 2) -> keras.Model:
    """The chapter's Q-network: two hidden layers of 24 ReLU units and a linear output per action."""
    return keras.Sequential([
        keras.Input((n_observations,)),
        keras.layers.Dense(24, activation="relu"),
        keras.layers.Dense(24, activation="relu"),
        keras.layers.Dense(n_actions, activation="linear"),
    ], name="book_ch6")


def save_plot(frame, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for seed, rows in frame.groupby("seed"):
        returns = rows["return"].to_numpy()
        smooth = np.convolve(returns, np.ones(SMOOTH) / SMOOTH, mode="valid") if len(returns) >= SMOOTH else returns
        ax.plot(np.arange(len(smooth)) + 1, smooth, label=f"seed {seed}")
    ax.axhline(475, color="grey", linestyle="--", label="solved (475)")
    ax.set(xlabel="episode", ylabel=f"return ({SMOOTH}-episode mean)", title="Chapter 6 DQN (Keras) on CartPole-v1")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"\nsaved the training curves to {path}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Chapter 6: the book's Keras DQN on CartPole-v1.")
    parser.add_argument("--quick", action="store_true", help="fewer seeds and episodes (a smoke test)")
    parser.add_argument("--plot", default=None, help="save the training curves to this PNG file")
    args = parser.parse_args(argv)
    seeds, episodes, eval_episodes = (2, 30, 20) if args.quick else (4, 300, 100)

    config = apply_preset(TrainConfig(env="CartPole-v1", algo="dqn", seed=0), "book-ch6-replay")
    config = dataclasses.replace(config, seeds=seeds, episodes=episodes, solve_episodes=eval_episodes)
    result = train(config, network=KerasQNetwork(book_network()))
    report = qlearn.evaluate(result, episodes=eval_episodes)

    frame = result.metrics_frame()
    last = frame[frame["episode"] >= episodes - min(100, episodes)].groupby("seed")["return"].mean()
    print(f"Chapter 6 DQN (Keras {keras.__version__}, JAX backend) on CartPole-v1: {episodes} episodes x {seeds} "
          f"seeds, {result.env_steps:,} env steps in {result.train_seconds:.1f} s "
          f"(+ {result.compile_seconds:.1f} s compiling)")
    print(f"  {'seed':>4}  {'last-episodes online return':>28}  {'greedy return':>14}")
    for seed, greedy in enumerate(report["per_seed_mean_return"]):
        print(f"  {seed:>4}  {last[seed]:>28.1f}  {greedy:>14.1f}")
    print(f"  mean greedy return {report['mean_return']:.1f} over {eval_episodes} episodes per seed; "
          f"random baseline {report['random']['mean_return']:.1f}; solved at {report['reward_threshold']}")
    if args.plot:
        save_plot(frame, args.plot)


if __name__ == "__main__":
    main()
