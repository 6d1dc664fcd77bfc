"""The host loop's env steps/s on LunarLander-v3 against the env's own stepping and SB3's loop.

Three loops step LunarLander-v3 with uniformly random actions and no learning, for the same budget:
- raw: Gymnasium's vector env alone (`SyncVectorEnv`, and `AsyncVectorEnv` beside it: the numbers
  that chose the synchronous one), actions drawn by numpy ahead of time: the limit;
- qlearn: `qlearn.train` through the host deep loop (`--algo dqn`, epsilon 1, `learning_starts`
  past the budget, so every step acts through the compiled network, observes into the replay
  buffer and skips the learn round), timed over its chunks after the first (which compiles);
- SB3: Stable-Baselines3's DQN `learn` with `learning_starts` past the budget and epsilon 1 (the
  same work: act, store, no gradient step), in its own process, torch on one thread.

Each is the median of `--repeats` runs; the ratios are printed. The target: qlearn >= 70% of the
raw vector env's steps/s at the same number of envs.

Measured (2-core CPU shared with other jobs, load average 4.6, `--envs 1 16 32 --steps 12000`):
raw sync 18,864 / 31,119 / 33,402 env steps/s, raw async 7,168 / 6,185 / 4,386, qlearn 2,182 /
14,092 / 16,373 (12% / 45% / 49% of raw sync: the 70% target is not met), SB3 8,449 / 11,571 /
10,380 (qlearn 0.26x / 1.22x / 1.58x). SB3 with epsilon 1 never runs its network; qlearn's step
always acts through it (one compiled call that also stores the transitions).

    python benchmarks/host_loop.py [--envs 1 8 32] [--steps 20000] [--repeats 3] [--quick] [--no-sb3]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time

ENV_ID = "LunarLander-v3"


def raw_steps_per_second(n_envs: int, steps: int, mode: str) -> float:
    """Env steps/s (all sub-envs together) of Gymnasium's vector env alone, random actions,
    same-step autoreset (the host loop's)."""
    import gymnasium
    import numpy as np

    kinds = {"sync": gymnasium.vector.SyncVectorEnv, "async": gymnasium.vector.AsyncVectorEnv}
    vec = kinds[mode]([lambda: gymnasium.make(ENV_ID) for _ in range(n_envs)],
                      autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP)
    vec.reset(seed=0)
    calls = max(1, steps // n_envs)
    actions = np.random.default_rng(0).integers(0, 4, (calls, n_envs))
    began = time.perf_counter()
    for row in actions:
        vec.step(row)
    seconds = time.perf_counter() - began
    vec.close()
    return calls * n_envs / seconds


def qlearn_steps_per_second(n_envs: int, steps: int) -> float:
    """Env steps/s of `qlearn.train`'s host loop, random actions, learning off, after its first chunk."""
    import qlearn

    chunks = 4
    result = qlearn.train(env=ENV_ID, algo="dqn", seeds=1, steps=steps, episodes=10**7, epsilon=1.0, epsilon_min=1.0,
                          eval_every=steps // chunks, chunk_steps=steps // chunks, solve_episodes=1, eval_episodes=0,
                          dqn={"hidden": (256, 256), "buffer_size": 50_000, "learning_starts": 10**9,
                               "num_envs": n_envs, "train_frequency": 4})
    timed = result.chunk_log[1:]  # the first chunk compiles the step
    done = [entry["steps"] for entry in result.chunk_log]
    return (done[-1] - done[0]) / sum(entry["seconds"] for entry in timed)


def sb3_steps_per_second(n_envs: int, steps: int) -> float:
    """Env steps/s of SB3's DQN `learn` with no learning (random actions, stored in its buffer)."""
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    env = make_vec_env(ENV_ID, n_envs=n_envs, seed=0)
    model = DQN("MlpPolicy", env, seed=0, device="cpu", learning_starts=10**9, buffer_size=50_000,
                exploration_initial_eps=1.0, exploration_final_eps=1.0, train_freq=4,
                policy_kwargs={"net_arch": [256, 256]}, verbose=0)
    model.learn(total_timesteps=1000)  # warm-up: the first calls build what torch builds lazily
    began = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - began)


def sb3_in_own_process(n_envs: int, steps: int) -> float | None:
    """`sb3_steps_per_second` in a fresh process (no JAX beside torch), or None without SB3."""
    if not all(importlib.util.find_spec(name) for name in ("torch", "stable_baselines3")):
        return None
    out = subprocess.run([sys.executable, __file__, "--sb3-only", str(n_envs), str(steps)], check=True,
                         capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="a smoke test: 2,000 steps, one repeat")
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--sb3-only", type=int, nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.sb3_only:
        print(sb3_steps_per_second(*args.sb3_only))
        return 0
    steps, repeats = (2000, 1) if args.quick else (args.steps, args.repeats)
    rows = []
    for n_envs in args.envs:
        budget = max(steps, 400 * n_envs)  # at least 100 steps of the vector env per timed chunk
        median = lambda f: statistics.median(f() for _ in range(repeats))  # noqa: E731
        row = {"envs": n_envs, "steps": budget,
               "raw_sync": median(lambda: raw_steps_per_second(n_envs, budget, "sync")),
               "raw_async": median(lambda: raw_steps_per_second(n_envs, budget, "async")),
               "qlearn": median(lambda: qlearn_steps_per_second(n_envs, budget))}
        sb3 = None if args.no_sb3 else [sb3_in_own_process(n_envs, budget) for _ in range(repeats)]
        row["sb3"] = None if not sb3 or sb3[0] is None else statistics.median(sb3)
        row["qlearn_over_raw"] = row["qlearn"] / row["raw_sync"]
        row["qlearn_over_sb3"] = None if row["sb3"] is None else row["qlearn"] / row["sb3"]
        rows.append(row)
        sb3_text = "n/a" if row["sb3"] is None else f"{row['sb3']:,.0f}"
        ratio = "" if row["qlearn_over_sb3"] is None else f", {row['qlearn_over_sb3']:.2f}x SB3"
        print(f"{n_envs:>3} envs: raw sync {row['raw_sync']:,.0f}/s, raw async {row['raw_async']:,.0f}/s, "
              f"qlearn loop {row['qlearn']:,.0f}/s ({row['qlearn_over_raw']:.0%} of raw sync{ratio}), "
              f"SB3 loop {sb3_text}/s", flush=True)
    print(json.dumps({"env": ENV_ID, "repeats": repeats, "load_average": os.getloadavg(), "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
