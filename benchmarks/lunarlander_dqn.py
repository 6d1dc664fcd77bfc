"""LunarLander-v3, one seed, default settings, whole process: qlearn's `lunarlander` preset against
SB3's DQN with rl-baselines3-zoo's LunarLander settings for the zoo's 1e5 steps.

Each side runs as a user would run it, in a process of its own, timed from outside (start-up,
imports, training and its evaluation included):
- qlearn: `qlearn train LunarLander-v3 --algo dqn --seeds 1 --json` (the preset is the default:
  greedy evaluations every 10,000 steps keep the best parameters and stop once solved; then 100
  fresh greedy episodes, the host env's default evaluation);
- SB3: `DQN("MlpPolicy", ...)` with the zoo's hyperparams/dqn.yml LunarLander-v2 entry (lr 6.3e-4,
  batch 128, buffer 50k, learning_starts 0, gamma 0.99, target_update_interval 250, train_freq 4,
  gradient_steps -1, exploration_fraction 0.12, exploration_final_eps 0.1, net_arch [256, 256])
  for 1e5 steps, then `evaluate_policy` on 100 deterministic episodes; torch on one thread.

Solved: greedy mean >= 200 over the 100 episodes (Gymnasium's threshold). Prints both sides and
SB3's wall time over qlearn's (the target: >= 3x, qlearn solved).

Measured on the 2-core CPU this was written on, shared with other jobs (load average 3.5-7):
qlearn 751 s whole process, greedy mean 221.3 (solved at the last evaluation, 100,000 steps);
SB3 438 s (414 s learning), greedy mean 105.4 +- 77.8 (not solved): SB3 / qlearn 0.58x, so the
3x target is not met. The same compute per step on both sides (a 128 x 256-256 gradient step per
env step) makes the two loops' speed the difference, and a one-env host step is dispatch-bound.

Needs box2d, torch and stable-baselines3 (`pip install -e '.[box2d]' torch==2.13.0 stable-baselines3`).

    python benchmarks/lunarlander_dqn.py [--seed 0] [--no-sb3] [--sb3-steps 100000]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

THRESHOLD = 200.0
ZOO_LUNARLANDER = {"learning_rate": 6.3e-4, "batch_size": 128, "buffer_size": 50_000, "learning_starts": 0,
                   "gamma": 0.99, "target_update_interval": 250, "train_freq": 4, "gradient_steps": -1,
                   "exploration_fraction": 0.12, "exploration_final_eps": 0.1,
                   "policy_kwargs": {"net_arch": [256, 256]}}
ZOO_N_TIMESTEPS = 100_000


def sb3_main(seed: int, steps: int) -> dict:
    """SB3's side, run in its own process (`--sb3-only`)."""
    import gymnasium
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.evaluation import evaluate_policy

    torch.set_num_threads(1)
    model = DQN("MlpPolicy", gymnasium.make("LunarLander-v3"), seed=seed, device="cpu", verbose=0, **ZOO_LUNARLANDER)
    began = time.perf_counter()
    model.learn(total_timesteps=steps)
    train_seconds = time.perf_counter() - began
    eval_env = gymnasium.make("LunarLander-v3")
    eval_env.reset(seed=seed + 10_000)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=100, deterministic=True)
    return {"train_seconds": train_seconds, "mean_return": float(mean), "std_return": float(std)}


def timed(command: list[str]) -> tuple[float, str]:
    began = time.perf_counter()
    out = subprocess.run(command, check=True, capture_output=True, text=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    return time.perf_counter() - began, out.stdout


def qlearn_side(seed: int) -> dict:
    qlearn_cli = str(Path(sys.executable).with_name("qlearn"))
    with tempfile.TemporaryDirectory() as folder:
        wall, stdout = timed([qlearn_cli, "train", "LunarLander-v3", "--algo", "dqn", "--seeds", "1", "--seed", str(seed),
                              "--out", str(Path(folder) / "run"), "--json"])
    summary = json.loads(stdout)
    evaluation = summary["eval"]
    return {"wall_seconds": wall, "mean_return": evaluation["mean_return"], "episodes": evaluation["episodes"],
            "solved": evaluation["mean_return"] >= THRESHOLD, "preset": summary.get("preset"),
            "env_steps": summary.get("env_steps"), "stopped_early": summary.get("stopped_early")}


def sb3_side(seed: int, steps: int) -> dict:
    wall, stdout = timed([sys.executable, __file__, "--sb3-only", "--seed", str(seed), "--sb3-steps", str(steps)])
    result = json.loads(stdout.strip().splitlines()[-1])
    return {**result, "wall_seconds": wall, "solved": result["mean_return"] >= THRESHOLD, "env_steps": steps}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sb3-steps", type=int, default=ZOO_N_TIMESTEPS)
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--sb3-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.sb3_only:
        print(json.dumps(sb3_main(args.seed, args.sb3_steps)))
        return 0
    ours = qlearn_side(args.seed)
    print(f"qlearn: {ours['wall_seconds']:.0f} s whole process, greedy mean {ours['mean_return']:.1f} over "
          f"{ours['episodes']} episodes, solved {ours['solved']}, {ours['env_steps']} env steps", flush=True)
    peer = None
    if not args.no_sb3 and all(importlib.util.find_spec(n) for n in ("torch", "stable_baselines3")):
        peer = sb3_side(args.seed, args.sb3_steps)
        print(f"SB3 (zoo settings, {args.sb3_steps} steps): {peer['wall_seconds']:.0f} s whole process "
              f"({peer['train_seconds']:.0f} s learn), greedy mean {peer['mean_return']:.1f} over 100 episodes, "
              f"solved {peer['solved']}", flush=True)
        print(f"SB3 wall / qlearn wall: {peer['wall_seconds'] / ours['wall_seconds']:.2f}x (target >= 3x, qlearn solved)")
    print(json.dumps({"qlearn": ours, "sb3": peer, "load_average": os.getloadavg()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
