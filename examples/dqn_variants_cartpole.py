"""DQN, double DQN, dueling DQN and both together on CartPole-v1, across seeds, with sound statistics.

Every variant starts from qlearn's tuned "cartpole" preset (64-64 MLP, Adam 2e-3, batch 64,
replay 50,000, one gradient step every 4 env steps, target network every 500 steps, three-step
returns, Huber loss, epsilon 1.0 -> 0.04 over the first 16% of the steps) and changes only its two
variant flags:

- DQN: the target r + gamma max_a' Q_target(s', a');
- double DQN (van Hasselt et al. 2016): the online network picks a', the target network values it,
  which removes most of max's upward bias;
- dueling DQN (Wang et al. 2016): the head splits into a state value V(s) and advantages A(s, a),
  Q = V + A - mean_a A;
- double + dueling.

For each variant this prints the best greedy policy's mean return per seed (qlearn keeps each
seed's best parameters from greedy checks of 100 episodes every 2,500 env steps; `qlearn.evaluate`
plays them on 100 fresh episodes), their mean and IQM with 95% stratified-bootstrap intervals
(`qlearn.analysis.stats`), the fraction of seeds solved (Gymnasium's mean return >= 475), the env
steps to the first solved check, and the probability that a seed of the variant beats a seed of
plain DQN. The online return per episode (IQM over seeds, 50-episode moving average, 95% band) is
saved as a plot (`--plot FILE`, default dqn_variants_cartpole.png).

Each variant trains the preset's budget, 100,000 env steps per seed, and stops once every seed is
solved (the double-DQN preset itself solved 25 of 25 seeds by 56,000 steps); the full run takes a
few minutes on a 2-core CPU. With 5 seeds the intervals are wide: read them before reading a
ranking.

    python examples/dqn_variants_cartpole.py [--quick] [--steps N] [--plot FILE]
"""

from __future__ import annotations

import argparse

import qlearn  # (before jax: splits lanes across CPU cores)

import numpy as np

from qlearn.analysis import plots, stats
from qlearn.presets import PRESETS, apply_preset
from qlearn.training import TrainConfig, train

VARIANTS = {
    "DQN": dict(double=False, dueling=False),
    "double DQN": dict(double=True, dueling=False),
    "dueling DQN": dict(double=False, dueling=True),
    "double + dueling": dict(double=True, dueling=True),
}
SOLVED = 475.0
WINDOW = 50


def run_variant(flags: dict, seeds: int, steps: int | None):
    """Train the cartpole preset with `flags` on `seeds` seeds (`steps`: env steps per seed, None
    for the preset's budget); (result, report)."""
    config = apply_preset(TrainConfig(env="CartPole-v1", algo="dqn", seeds=seeds), "cartpole")
    budget = {} if steps is None else {"steps": steps, "episodes": steps}
    result = train(config, **budget, **flags)
    return result, qlearn.evaluate(result, episodes=100)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds, 4,000 steps (a smoke test)")
    parser.add_argument("--steps", type=int, default=None, help="env steps per seed (default: the preset's 100,000)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per variant (default 5)")
    parser.add_argument("--plot", default="dqn_variants_cartpole.png", help="PNG file for the learning curves")
    args = parser.parse_args(argv)
    seeds = args.seeds or (2 if args.quick else 5)
    steps = args.steps or (4000 if args.quick else None)
    budget = f"{steps:,}" if steps else f"{PRESETS['cartpole']['train']['steps']:,} (the preset's budget)"
    print(f"CartPole-v1, preset 'cartpole', {seeds} seeds x {budget} env steps per variant, stopping once all are solved")

    returns, curves, lines = {}, {}, []
    for name, flags in VARIANTS.items():
        result, report = run_variant(flags, seeds, steps)
        per_seed = np.asarray(report["per_seed_mean_return"], float)
        returns[name] = per_seed
        solved_steps = [int(s) for s in result.solved_step if s >= 0]
        curves[name] = stats.sample_efficiency_curve(plots.episode_matrix(result.metrics_frame())[0],
                                                     window=WINDOW, points=100, reps=500)
        print(f"\n{name}: {result.env_steps:,} env steps in {result.train_seconds:.1f} s "
              f"(+ {result.compile_seconds:.1f} s compiling)" + (", stopped early: all solved" if result.stopped_early else ""))
        print("  greedy mean return per seed: " + " ".join(f"{v:.1f}" for v in per_seed))
        print("  env steps to solve per seed: "
              + ", ".join(f"{int(s):,}" if s >= 0 else "-" for s in result.solved_step))
        mean = stats.bootstrap_ci(per_seed, stats.mean)
        iqm = stats.bootstrap_ci(per_seed, stats.iqm)
        fraction = float(np.mean(per_seed >= SOLVED))
        median_steps = f"{np.median(solved_steps):,.0f}" if solved_steps else "-"
        lines.append(f"  {name:<17} {mean.value:>6.1f} [{mean.low:5.1f}, {mean.high:5.1f}]"
                     f"  {iqm.value:>6.1f} [{iqm.low:5.1f}, {iqm.high:5.1f}]"
                     f"  {fraction:>7.2f}  {len(solved_steps)}/{seeds}  {median_steps:>10}")
        random_return = report["random"]["mean_return"]

    print(f"\nper variant (greedy return of each seed's best parameters; 95% bootstrap CIs; random policy "
          f"{random_return:.1f})")
    print(f"  {'variant':<17} {'mean [95% CI]':>21}  {'IQM [95% CI]':>21}  {'solved':>7}  {'ever':>4}  "
          f"{'median steps':>10}")
    print("\n".join(lines))
    print("\nP(a seed of the variant beats a seed of DQN), 95% CI:")
    for name in list(VARIANTS)[1:]:
        p = stats.probability_of_improvement(returns[name], returns["DQN"])
        print(f"  {name:<17} {p.value:.2f} [{p.low:.2f}, {p.high:.2f}]")

    figure = plots.plot_learning_curves(
        curves, ylabel="online return per episode",
        title=f"CartPole-v1: IQM over {seeds} seeds of the {WINDOW}-episode mean return, 95% CI")
    plots.save(figure, args.plot)
    print(f"\nlearning curves saved to {args.plot}")


if __name__ == "__main__":
    main()
