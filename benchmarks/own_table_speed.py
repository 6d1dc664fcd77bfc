"""Your own toy-text env, compiled from its `P` table, against the host loop on the same env.

A 12 x 12 slippery FrozenLake map (Gymnasium's env, `generate_random_map(12, p=0.95, seed=0)`, 100-step
limit) is trained twice with the same Q-learning settings, both calls timed whole (the table's
check against `step`, compiling, training, with the compilation cache off, `QLEARN_NO_CACHE=1`):

(a) `qlearn.make(gym_env)`: the env's `P` table checked and compiled to a native tabular env;
(b) `HostEnv(gym_env)`: the same Gymnasium env stepped by the host loop, as an env without a table.

Speed is env steps / whole-call seconds; the compiled run also reports the optimum from its table.

    python benchmarks/own_table_speed.py [--seeds 16] [--episodes 2000] [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ["QLEARN_NO_CACHE"] = "1"  # a cold cache: compiling is part of the compiled run's time

import qlearn  # noqa: E402  (after the cache switch; before jax: it sets XLA_FLAGS)

import gymnasium  # noqa: E402
from gymnasium.envs.toy_text.frozen_lake import generate_random_map  # noqa: E402

from qlearn.envs import HostEnv, TabularEnv  # noqa: E402

SETTINGS = dict(alpha=0.1, gamma=0.99, epsilon=0.1, eval_episodes=100)
TARGET_RATIO = 20.0


def gridworld() -> gymnasium.Env:
    return gymnasium.make("FrozenLake-v1", desc=generate_random_map(12, p=0.95, seed=0), is_slippery=True, max_episode_steps=100)


def timed(env, seeds: int, episodes: int) -> dict:
    began = time.perf_counter()
    result = qlearn.train(env=env, seeds=seeds, episodes=episodes, **SETTINGS)
    seconds = time.perf_counter() - began
    return {"env_steps": int(result.env_steps), "seconds": round(seconds, 2), "steps_per_second": result.env_steps / seconds}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=16)
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--quick", action="store_true", help="4 seeds, 100 episodes")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.seeds, args.episodes = 4, 100
    began = time.perf_counter()
    compiled = qlearn.make(gridworld())
    assert isinstance(compiled, TabularEnv), "the FrozenLake table matches its step"
    native = timed(compiled, args.seeds, args.episodes)
    native["seconds_with_make"] = round(time.perf_counter() - began, 2)
    optimum = qlearn.optimal(compiled, gamma=SETTINGS["gamma"])
    host = timed(HostEnv(gridworld()), args.seeds, args.episodes)
    ratio = native["steps_per_second"] / host["steps_per_second"]
    report = {"seeds": args.seeds, "episodes": args.episodes, "compiled": native, "host": host, "ratio": ratio,
              "target_ratio": TARGET_RATIO, "pass": ratio >= TARGET_RATIO,
              "optimum_mean_return": optimum.mean_return, "optimum_success_rate": optimum.success_rate}
    if args.json:
        print(json.dumps(report))
    else:
        print(f"12x12 slippery gridworld, {args.seeds} seeds x {args.episodes} episodes, whole calls, cold cache")
        print(f"  compiled from its P table: {native['steps_per_second']:>12,.0f} steps/s ({native['seconds']} s)")
        print(f"  host loop, no table:       {host['steps_per_second']:>12,.0f} steps/s ({host['seconds']} s)")
        print(f"  ratio {ratio:.1f}x (target {TARGET_RATIO:.0f}x); optimum {optimum.mean_return:.3f} "
              f"(success {optimum.success_rate:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
