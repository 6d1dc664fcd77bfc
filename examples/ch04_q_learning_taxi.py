"""Chapter 4: teaching the smartcab with Q-learning.

The book's Q-learning loop: a Q-table of 500 states x 6 actions, epsilon-greedy actions, and after
every step the update

    Q(s, a) <- (1 - alpha) Q(s, a) + alpha (r + gamma max_a' Q(s', a'))

here with alpha 0.1, gamma 0.9 and epsilon 0.1, plus a variant whose epsilon starts at 1 and decays
every episode (the book's own gamma is 0.1, its decay 0.99 from epsilon 0.1: presets book-ch4 and
book-ch4-decay, run in docs/tutorials/reproduce.md). qlearn trains several seeds at once in one compiled program; for each seed this
prints the mean online return of the last 100 training episodes (exploration included), and the
exact expected return of the learned greedy policy (`mdp.evaluate_policy` on Taxi's transition
table under the 200-step limit), beside the optimum (`mdp.optimal`, 7.93) and the random
baseline. Finally one greedy episode is shown with Gymnasium's own ANSI rendering.

    python examples/ch04_q_learning_taxi.py [--quick]
"""

from __future__ import annotations

import argparse

import qlearn  # noqa: F401  (before jax: splits lanes across CPU cores)

import jax
import numpy as np

from qlearn import mdp
from qlearn.envs import make, to_gymnasium
from qlearn.training import TrainConfig, train

ACTIONS = ("south", "north", "east", "west", "pickup", "drop-off")


def greedy_value(result, lane: int, table, max_steps) -> mdp.PolicyValue:
    """Exact value of lane `lane`'s greedy policy (ties split evenly, as its random tie-break)."""
    state = jax.tree.map(lambda x: x[lane], result.agent_states)
    probs = np.asarray(result.agent.policy_probs(state, table.n_states), np.float64)
    return mdp.evaluate_policy(table, probs, max_steps)


def run_variant(name: str, config: TrainConfig, table, max_steps, optimum: float) -> np.ndarray:
    result = train(config)
    frame = result.metrics_frame()
    last = frame[frame["episode"] >= config.episodes - 100].groupby("seed")["return"].mean()
    print(f"\n{name}: {config.episodes:,} episodes x {config.seeds} seeds, {result.env_steps:,} env steps "
          f"in {result.train_seconds:.1f} s (+ {result.compile_seconds:.1f} s compiling)")
    print(f"  {'seed':>4}  {'last-100 online return':>23}  {'greedy exact return':>20}  {'gap to optimum':>15}")
    greedy = []
    for seed in range(config.seeds):
        value = greedy_value(result, seed, table, max_steps).mean_return
        greedy.append(value)
        print(f"  {seed:>4}  {last[seed]:>23.2f}  {value:>20.3f}  {optimum - value:>15.3f}")
    greedy = np.array(greedy)
    print(f"  mean greedy exact return {greedy.mean():.3f}; worst seed {greedy.min():.3f} (optimum {optimum:.2f})")
    return result


def show_greedy_episode(result, env, seed: int = 7) -> None:
    """One episode of seed 0's greedy policy, drawn by Gymnasium's Taxi renderer."""
    q = np.asarray(result.agent_states.values()[0])
    gym_env = to_gymnasium(env, render_mode="ansi")
    obs, _ = gym_env.reset(seed=seed)
    print("\nA greedy episode of seed 0 (Gymnasium's ANSI rendering):")
    print(gym_env.render())
    total, done, steps = 0.0, False, 0
    while not done:
        action = int(np.argmax(q[obs]))
        obs, reward, terminated, truncated, _ = gym_env.step(action)
        total, steps, done = total + reward, steps + 1, terminated or truncated
        print(gym_env.render())
    print(f"delivered in {steps} steps, return {total:.0f}")
    gym_env.close()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Chapter 4: Q-learning on Taxi.")
    parser.add_argument("--quick", action="store_true", help="fewer seeds (a smoke test)")
    args = parser.parse_args(argv)
    seeds, episodes = (2, 10_000) if args.quick else (8, 20_000)
    env = make("Taxi-v4")
    table, max_steps = env.transition_table(), env.spec.max_steps
    solution = mdp.optimal(env)
    print(f"Taxi-v4 (200-step limit): optimum {solution.horizon_optimum:.2f}, "
          f"random baseline {solution.random_return:.1f} (exact expected returns)")
    common = dict(env="Taxi-v4", algo="q-learning", seeds=seeds, episodes=episodes, alpha=0.1, gamma=0.9)
    result = run_variant("Q-learning, epsilon 0.1", TrainConfig(**common, epsilon=0.1), table, max_steps,
                         solution.horizon_optimum)
    run_variant("Q-learning, epsilon 1.0 decaying x0.999 per episode to 0.01",
                TrainConfig(**common, epsilon=1.0, epsilon_decay=0.999, epsilon_min=0.01),
                table, max_steps, solution.horizon_optimum)
    show_greedy_episode(result, env)


if __name__ == "__main__":
    main()
